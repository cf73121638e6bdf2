#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/shard.h"
#include "trajrobust/summary.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{"info",
                        "Summarise shards (files or folders): scenes, agents, targets by type, map features\n"
                        "by kind. Every checksum is verified; a defect is an error.",
                        "PATH...",
                        {{"json", "", "print JSON instead of text", ""}}};
}  // namespace

int cmd_info(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  if (args->positional().empty()) throw UsageError("needs at least one PATH (a shard file or a folder of shards)");
  const DatasetSummary s = summarize(list_shards(args->positional()));
  std::cout << (args->has("json") ? s.to_json() : s.to_text());
  return 0;
}

}  // namespace trajrobust::cli
