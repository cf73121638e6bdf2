#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/cluster.h"
#include "trajrobust/distributed.h"
#include "src/cli/progress.h"
#include "trajrobust/error.h"
#include "trajrobust/export.h"
#include "trajrobust/process.h"
#include "trajrobust/shard.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "export",
    "Write each perturbed input as Waymo Open Motion Dataset records another model's own\n"
    "pipeline reads: one folder per perturbation label, one TFRecord file (Scenario protos or\n"
    "tf.Examples) per input shard, and OUT/manifest.json (source fingerprint, perturbations, seed, format,\n"
    "every file's SHA-256). The draws are the sweep's for the same seed. See\n"
    "docs/external-models.md.",
    "",
    {{"data", "PATH[,PATH]", "shard files or folders", ""},
     {"perturbations", "P[,P]", "perturbations (trajrobust perturbations lists them)", study_perturbation_list()},
     {"out", "DIR", "output folder (created if missing)", ""},
     {"format", "F", "scenario (scenario.proto's Scenario) or tf_example (WOMD's fixed-size tf.Example layout)", "scenario"},
     {"tf-example-version", "V", "with tf_example: 1.0 (20,000 roadgraph samples) or 1.2 (30,000)", "1.0"},
     {"seed", "S", "seed of the random perturbations", "0"},
     {"threads", "N", "worker threads (0 = all cores)", "0"},
     {"quiet", "", "no progress on stderr", ""}}};
}  // namespace

int cmd_export(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  ExportOptions o;
  o.data = args->required("data");
  o.out = args->required("out");
  o.format = parse_export_format(args->choice("format", {"scenario", "tf_example"}), "--format");
  o.tf_example_version = args->choice("tf-example-version", {"1.0", "1.2"});
  if (args->has("tf-example-version") && o.format != ExportFormat::kTfExample)
    throw UsageError("--tf-example-version: only with --format tf_example");
  o.perturbations = parse_perturbation_list(args->str("perturbations"));
  o.seed = args->seed("seed");
  const auto threads = args->integer("threads", 0, 1024);
  o.shards = list_shards(split_commas(o.data));
  // Under MPI (docs/distributed.md) every rank counts the shards and agrees on
  // the inputs, then exports its share (balanced by scenes) into rank 0's folder.
  Cluster& job = cluster();
  if (job.distributed())
    o.share = [&] {
      const ShardCensus census = census_shards(o.shards);
      agree_on_inputs("", false, {build_digest(), census.digest, command_digest(argc, argv)});
      return share_shards(census, census.scenes).plan[static_cast<std::size_t>(job.rank())];
    };
  const ThreadLimit limit(static_cast<int>(threads));
  Progress progress("export", "files", !args->has("quiet") && job.root());
  o.progress = [&](uint64_t done, uint64_t total) { progress.update(done, total); };
  const ExportResult r = export_dataset(o);
  if (!args->has("quiet") && job.root())
    std::cout << "exported " << r.scenes << " scenes under " << o.perturbations.size() << " perturbations: " << r.records
              << " records in " << r.files << " files (" << r.bytes << " bytes) into " << o.out << "\n";
  return 0;
}

}  // namespace trajrobust::cli
