// Per-trajectory metrics in the world frame (definitions: docs/metrics.md).
#pragma once

#include <array>
#include <cstdint>

#include "trajrobust/batch.h"
#include "trajrobust/predictor.h"
#include "trajrobust/waymo_metrics.h"

namespace trajrobust {

enum class MetricCompat {
  kStandard,  // minADE averaged over valid ground-truth steps only
  kIfac23,    // the reference implementation: invalid steps count as zero error but stay in the divisor
};

// Waymo's miss-rate horizons: steps after the current one, and the lateral /
// longitudinal thresholds (metres) at full speed scale.
struct Horizon {
  int step;
  float lateral, longitudinal;
  const char* label;
};
inline constexpr std::array<Horizon, 3> kHorizons = {{{30, 1.0f, 2.0f, "3s"}, {50, 1.8f, 3.6f, "5s"}, {80, 3.0f, 6.0f, "8s"}}};
inline constexpr float kMissScaleLowSpeed = 1.4f, kMissScaleHighSpeed = 11.0f;  // m/s
inline constexpr float kMissScaleMin = 0.5f;

struct TrajectoryMetrics {
  float min_ade = 0;
  std::array<float, kHorizons.size()> min_fde{};  // NaN where the ground truth is invalid at the horizon
  std::array<int8_t, kHorizons.size()> miss{};    // 1 miss, 0 hit, -1 ground truth invalid at the horizon
  uint8_t valid_future = 0;                       // valid ground-truth steps
  bool scored = false;                            // false: excluded (no valid future step, or nothing observed)
  WaymoObjectMetrics waymo;                       // compute_waymo_metrics (waymo_metrics.h)
};

float miss_threshold_scale(float speed);

// The future steps a prediction is scored at: every one (the sweep; 80-point
// trajectories), or Waymo's submission steps 15, 20, ..., 90 (16-point 2 Hz
// trajectories), as Waymo's motion metrics score them.
enum class ScoredSteps { kAll, kSubmission2Hz };
// 1 for each future step (0 = the step after the current one) a prediction is scored at.
const std::array<uint8_t, kFutureSteps>& scored_step_mask(ScoredSteps steps);

// Metrics of every filled slot. `pred` is in the world frame. Only `steps`
// count: the valid ground-truth steps among them make minADE's average (ifac23:
// all of them are the divisor), and a horizon outside them is not scored.
void compute_metrics(const AgentBatch& batch, const ModelInput& in, const Prediction& pred, MetricCompat compat,
                     TrajectoryMetrics* out, ScoredSteps steps = ScoredSteps::kAll);

}  // namespace trajrobust
