// `trajrobust score`: another model's predictions, in Waymo's submission
// format, scored against a dataset's ground truth with the sweep's metrics
// and written in the sweep's layout (summary.json, per_trajectory.csv,
// histograms.csv, table.md), so an external model's rows read like the
// built-in models'. docs/metrics.md says how each trajectory form is scored.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "trajrobust/cluster.h"
#include "trajrobust/metrics.h"
#include "trajrobust/perturbation.h"
#include "trajrobust/reducer.h"

namespace trajrobust {

// One set of predictions: the model's output on the input perturbed by `perturbation`.
struct PredictionSource {
  Perturbation perturbation;
  std::string path;  // a submission file, a folder or glob of its shards, or a .tar.gz
};

struct ScoreConfig {
  std::vector<std::string> shards, data_labels;
  std::string model;                         // the model column's name
  std::vector<PredictionSource> predictions;  // one must be "original": every delta is against it
  MetricCompat compat = MetricCompat::kStandard;
  ReducerOptions reducer;
  bool allow_missing = false;                 // score what is there instead of failing on a missing prediction
  int batch_size = kDefaultBatchSize;         // targets per batch (no output depends on it)
};

// At most this many trajectories per object, ranked by confidence (the challenge's limit).
inline constexpr int kMaxSubmittedTrajectories = 6;

struct ScoreProblem {
  std::string text;      // one line: "FILE: scenario S[ object O]: problem"
  bool missing = false;  // a missing prediction: what --allow-missing tolerates
};

struct ScoreCheck {
  std::vector<ScoreProblem> problems;  // the sources' own problems first, then the data's order
  uint64_t missing = 0;                 // tracks to predict without a prediction, over every source
  uint64_t targets = 0, predicted = 0;  // tracks to predict in the data, and of them predicted, over every source
};

// Every source read, indexed and checked against the data (what --check reports).
class LoadedPredictions {
 public:
  // Reads every source and checks it against all of config.shards. Throws
  // Error naming a file that cannot be read.
  explicit LoadedPredictions(const ScoreConfig& config);
  // Reads every source only: check_share() checks them.
  enum class ReadOnly { kReadOnly };
  LoadedPredictions(const ScoreConfig& config, ReadOnly);
  ~LoadedPredictions();
  LoadedPredictions(const LoadedPredictions&) = delete;
  LoadedPredictions& operator=(const LoadedPredictions&) = delete;

  // A distributed score's check (docs/distributed.md), on every rank
  // together: this rank checks `share` (indices into config.shards), rank 0
  // puts every rank's findings in the data's order, and every rank receives
  // the whole check, the same as one process's. score_predictions then
  // scores only `share`.
  void check_share(const ScoreConfig& config, const std::vector<std::size_t>& share);
  // What was read, as a digest the ranks of a distributed score agree on.
  InputDigest digest() const;
  const ScoreCheck& check() const;
  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
  friend struct ScoreAccess;
};

struct ScoreResult {
  Reducer reducer;
  ScoreCheck check;
};

// Throws Error naming the check's first problem (and how many more) other
// than a missing prediction, or a missing one too without allow_missing.
void refuse_problems(const ScoreConfig& config, const ScoreCheck& check);
// Scores loaded predictions (the same `config`) on the shards they were
// checked against, after refuse_problems.
ScoreResult score_predictions(const ScoreConfig& config, const LoadedPredictions& loaded);
// Both steps.
ScoreResult run_score(const ScoreConfig& config);

// summary.json's "config" of a score.
std::string describe_score(const ScoreConfig& config);

}  // namespace trajrobust
