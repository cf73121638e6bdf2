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
  explicit LoadedPredictions(const ScoreConfig& config);  // throws Error naming a file that cannot be read
  ~LoadedPredictions();
  LoadedPredictions(const LoadedPredictions&) = delete;
  LoadedPredictions& operator=(const LoadedPredictions&) = delete;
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

// Scores loaded predictions (the same `config`). A problem other than a
// missing prediction, or a missing one without allow_missing, is an Error
// naming the first (and how many more).
ScoreResult score_predictions(const ScoreConfig& config, const LoadedPredictions& loaded);
// Both steps.
ScoreResult run_score(const ScoreConfig& config);

// summary.json's "config" of a score.
std::string describe_score(const ScoreConfig& config);

}  // namespace trajrobust
