#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{"validate",
                        "Check shards completely: header, directory, bounds, offsets, every column's\n"
                        "checksum and every value. Exits 0 only when every shard passes.",
                        "PATH...",
                        {{"quiet", "", "print only failures and the final count", ""}}};
}  // namespace

int cmd_validate(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  if (args->positional().empty()) throw UsageError("needs at least one PATH (a shard file or a folder of shards)");
  const auto paths = list_shards(args->positional());
  std::size_t failed = 0;
  for (const auto& p : paths) {
    try {
      const auto sh = Shard::open(p, Verify::kFull);
      if (!args->has("quiet")) std::cout << "ok    " << p << " (" << sh->num_scenes() << " scenes)\n";
    } catch (const Error& e) {
      ++failed;
      std::cout << "FAIL  " << e.what() << "\n";
    }
  }
  std::cout << "validate: " << (paths.size() - failed) << " shards ok, " << failed << " bad\n";
  return failed == 0 ? 0 : 1;
}

}  // namespace trajrobust::cli
