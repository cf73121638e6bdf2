#include <algorithm>
#include <filesystem>
#include <iostream>

#include "datasets/womd/womd.h"
#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/cluster.h"
#include "trajrobust/distributed.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "import-womd",
    "Import Waymo Open Motion Dataset TFRecord files into shards: Scenario protobufs (the\n"
    "scenario/ files, v1.1 and later) or tf.Example records (the tf_example/ files, with\n"
    "20,000 roadgraph samples in v1.0, 30,000 in v1.2); each record's kind is detected. A\n"
    "folder means every regular file in it, in name order. See docs/datasets.md.",
    "FILE|DIR...",
    {{"out", "DIR", "output dataset folder (created if missing)", ""},
     {"scenes-per-shard", "M", "scenes per shard file", "100"},
     {"skip-bad", "", "skip bad records (counted and listed at the end) instead of stopping", ""},
     {"quiet", "", "no summary line", ""}}};

std::vector<std::string> record_files(const std::vector<std::string>& paths) {
  std::vector<std::string> out;
  for (const auto& p : paths) {
    std::error_code ec;
    if (std::filesystem::is_directory(p, ec)) {
      std::vector<std::string> in_dir;
      for (const auto& e : std::filesystem::directory_iterator(p, ec))
        if (e.is_regular_file()) in_dir.push_back(e.path().string());
      if (ec) throw Error(p + ": cannot list: " + ec.message());
      std::sort(in_dir.begin(), in_dir.end());
      if (in_dir.empty()) throw Error(p + ": no files in the folder");
      out.insert(out.end(), in_dir.begin(), in_dir.end());
    } else if (std::filesystem::is_regular_file(p, ec)) {
      out.push_back(p);
    } else {
      throw Error(p + ": no such file or folder");
    }
  }
  return out;
}
}  // namespace

int cmd_import_womd(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  if (args->positional().empty()) throw UsageError("needs at least one FILE or DIR of TFRecords");
  womd::ImportOptions opt;
  opt.out = args->required("out");
  opt.scenes_per_shard = static_cast<uint32_t>(args->integer("scenes-per-shard", 1, 1'000'000));
  opt.skip_bad = args->has("skip-bad");
  opt.producer = "trajrobust import-womd";
  const std::vector<std::string> files = record_files(args->positional());
  // Under MPI (docs/distributed.md) the ranks agree on the files and the
  // command, frame the files between them and write one process's shards.
  Cluster& job = cluster();
  if (job.distributed())
    opt.agree = [&] { agree_on_inputs("", false, {build_digest(), womd::input_digest(files), command_digest(argc, argv)}); };
  const auto res = womd::import_scenarios(files, opt);
  if (!job.root()) return 0;
  for (const auto& s : res.skipped) std::cerr << "skipped: " << s << "\n";
  if (!args->has("quiet"))
    std::cout << "imported " << res.scenes << " scenes from " << res.records << " records in " << res.files << " files ("
              << res.bytes << " bytes) into " << res.shards << " shards in " << opt.out
              << (res.skipped.empty() ? "" : "; skipped " + std::to_string(res.skipped.size()) + " bad records (listed above)") << "\n";
  return 0;
}

}  // namespace trajrobust::cli
