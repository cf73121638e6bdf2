// The robustness sweep: stream shards as batches, run every model on every
// perturbation of each batch, reduce per-trajectory metrics.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "trajrobust/perturbation.h"
#include "trajrobust/predictor.h"
#include "trajrobust/reducer.h"

namespace trajrobust {

struct SweepConfig {
  std::vector<std::string> shards;
  std::vector<std::string> models;
  ModelOptions model_options;  // weights folder, engine or torch backend
  std::vector<Perturbation> perturbations;  // "original" is added first if missing
  uint64_t seed = 0;
  int batch_size = kDefaultBatchSize;
  MetricCompat compat = MetricCompat::kStandard;
  ReducerOptions reducer;
  // Called from one thread with (targets done, total) as batches finish.
  std::function<void(uint64_t, uint64_t)> progress;
};

// Runs on the threads TBB may use (tbb::global_control limits them). The result
// does not depend on the number of threads.
Reducer run_sweep(const SweepConfig& config);

// Fully verifies every shard (checksums and values) and counts its tracks to predict.
uint64_t verify_and_count_targets(const std::vector<std::string>& shards);

}  // namespace trajrobust
