#include <chrono>
#include <iostream>
#include <optional>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/cluster.h"
#include "trajrobust/data_dir.h"
#include "trajrobust/distributed.h"
#include "trajrobust/error.h"
#include "trajrobust/io.h"
#include "trajrobust/score.h"
#include "trajrobust/shard.h"
#include "trajrobust/sweep.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "score",
    "Score another model's predictions in Waymo's submission format (a serialized\n"
    "MotionChallengeSubmission, a folder or glob of its shards, or the .tar.gz Waymo's\n"
    "instructions make) against the data's ground truth, one prediction set per input\n"
    "perturbation, and write the sweep's outputs (summary.json, per_trajectory.csv,\n"
    "histograms.csv, table.md, the density figure) with NAME as the model. 16-point\n"
    "trajectories are scored at steps 15, 20, ..., 90; 80-point ones at every step. See\n"
    "docs/metrics.md and docs/external-models.md.",
    "",
    {{"data", "PATH[,PATH]", "shard files or folders (the data the predictions were made on)", ""},
     {"model", "NAME", "the model's name in the outputs", ""},
     {"predictions", "LABEL=PATH[,...]", "the predictions on each perturbation's input; one must be original=PATH", ""},
     {"out", "RUN", "run folder (created if missing); not needed with --check", ""},
     {"metric-compat", "MODE", "standard, or ifac23 for the reference implementation's minADE", "standard"},
     {"allow-missing", "", "score what is there, and report how much was missing, instead of failing", ""},
     {"batch", "N", "targets per batch, a power of two (no output depends on it)", "64"},
     {"check", "", "only validate the predictions: list every problem, write nothing", ""},
     {"no-plots", "", "skip the density figure (it needs python3-matplotlib)", ""},
     {"quiet", "", "no summary line", ""}}};

// "original=a.bin,noisy_heading:deg=45,sigma_deg=5=b.bin": a new pair starts
// where an item begins with a perturbation's name; the path is after the last '='.
std::vector<PredictionSource> parse_predictions(const std::string& text) {
  std::vector<std::string> items;
  for (const auto& piece : split_commas(text)) {
    const std::string head = piece.substr(0, piece.find_first_of(":="));
    bool starts = false;
    for (const auto& spec : perturbation_specs()) starts = starts || head == spec.name;
    if (starts || items.empty()) items.push_back(piece);
    else items.back() += "," + piece;
  }
  std::vector<PredictionSource> out;
  for (const auto& item : items) {
    const auto eq = item.rfind('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == item.size())
      throw UsageError("--predictions: '" + item + "' is not LABEL=PATH");
    try {
      out.push_back({parse_perturbation(item.substr(0, eq), "--predictions"), item.substr(eq + 1)});
    } catch (const Error& e) {
      throw UsageError(e.what());
    }
  }
  return out;
}
}  // namespace

int cmd_score(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  ScoreConfig cfg;
  const std::string data = args->required("data");
  cfg.model = args->required("model");
  cfg.predictions = parse_predictions(args->required("predictions"));
  cfg.compat = args->choice("metric-compat", {"standard", "ifac23"}) == "ifac23" ? MetricCompat::kIfac23 : MetricCompat::kStandard;
  cfg.allow_missing = args->has("allow-missing");
  cfg.batch_size = static_cast<int>(args->power_of_two("batch", 1 << 16));
  const bool check_only = args->has("check");
  const std::string out = check_only ? args->str("out") : args->required("out");
  cfg.data_labels = split_commas(data);
  cfg.shards = list_shards(cfg.data_labels);

  // Under MPI (docs/distributed.md) every rank reads the predictions and
  // agrees with the others on the inputs, checks and scores its share of the
  // shards; rank 0 assembles the check, merges the scores and alone writes.
  Cluster& job = cluster();
  std::optional<OutputDir> dir;
  if (!check_only && job.root()) dir.emplace(out, "score", is_run_output);  // a folder that is not a run's is refused before any work
  const auto start = std::chrono::steady_clock::now();
  std::optional<LoadedPredictions> loaded;
  std::optional<ShardCensus> census;
  std::optional<ShardShare> share;
  if (job.distributed()) {
    census = census_shards(cfg.shards);
    loaded.emplace(cfg, LoadedPredictions::ReadOnly::kReadOnly);
    agree_on_inputs("", false, {build_digest(), census->digest, loaded->digest(), command_digest(argc, argv)});
    share = share_shards(*census);
    loaded->check_share(cfg, share->plan[static_cast<std::size_t>(job.rank())]);
  } else {
    loaded.emplace(cfg);
  }
  const ScoreCheck& check = loaded->check();
  if (check_only) {
    if (job.root()) {
      for (const auto& p : check.problems) std::cout << p.text << "\n";
      std::cout << check.problems.size() << " problems; " << check.predicted << " of " << check.targets
                << " tracks to predict have a prediction\n";
    }
    return check.problems.empty() ? 0 : 1;
  }
  try {
    refuse_problems(cfg, check);
  } catch (const Error& e) {
    if (job.distributed()) throw JobError(e.what(), 1);  // every rank holds the same check: rank 0 says it once
    throw;
  }
  ScoreResult r = score_predictions(cfg, *loaded);
  MergeRecord merge;
  if (job.distributed()) {
    const double own = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    r.reducer = merge_at_root(std::move(r.reducer), own, &merge);
  }
  if (!job.root()) {  // rank 0 writes; the others wait until it has
    job.barrier();
    return 0;
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const RunOutputs outputs = write_run_outputs(r.reducer, describe_score(cfg), *dir);
  const bool plots = !args->has("no-plots") && cfg.predictions.size() > 1;
  auto run = run_record(r.reducer, seconds);
  if (job.distributed()) run["mpi"] = describe_job(*census, *share, merge);
  commit_with_plots(*dir, std::move(run), plots ? tools_dir() + "/plot_density.py" : "");
  job.barrier();
  if (!args->has("quiet")) {
    std::cout << outputs.table_md << "\nscored " << r.check.predicted << " of " << r.check.targets << " tracks to predict";
    if (r.check.missing > 0) std::cout << " (" << r.check.missing << " without a prediction, left out: --allow-missing)";
    std::cout << "; wrote " << out << "/{summary.json,per_trajectory.csv,histograms.csv,table.md,run.json"
              << (plots ? ",density_delta.png" : "") << "}\n";
  }
  return 0;
}

}  // namespace trajrobust::cli
