// Waymo's motion-prediction metric set, computed the way Waymo's evaluation
// (motion_metrics.cc, motion_metrics_utils.cc in waymo-research/waymo-open-dataset)
// computes it: minADE, minFDE, miss rate, overlap rate, mAP and soft mAP at 3, 5
// and 8 s, on the 2 Hz prediction grid, per object type and per trajectory-type
// bucket. Definitions and the points Waymo's code leaves open: docs/metrics.md
// ("Waymo's metric set") and docs/design/waymo-motion-metrics.md.
//
// Two halves, so that a result never depends on how the data was batched:
// - per object, `compute_waymo_metrics` keeps what each metric needs (a few
//   bytes, in TrajectoryMetrics::waymo);
// - per (model, perturbation), `WaymoAccumulator` gathers those over the whole
//   dataset and turns them into metric values only at the end, as Waymo's
//   ComputeMotionMetrics does (mAP ranks confidences across every object).
#pragma once

#include <array>
#include <cstdint>
#include <string_view>
#include <utility>
#include <vector>

#include "trajrobust/types.h"

namespace trajrobust {

class AgentBatch;
struct Prediction;
struct TrajectoryMetrics;

// Waymo's TrajectoryType (motion_metrics_utils.h), in its numbering.
enum class TrajectoryType : uint8_t {
  kStationary = 0,
  kStraight = 1,
  kStraightLeft = 2,
  kStraightRight = 3,
  kLeftUTurn = 4,
  kLeftTurn = 5,
  kRightUTurn = 6,
  kRightTurn = 7,
};
inline constexpr int kTrajectoryTypeCount = 8;
inline constexpr uint8_t kUnclassified = 255;  // no valid current state or no valid future state
std::string_view trajectory_type_name(uint8_t type);  // "stationary", ..., "unclassified"

// ClassifyTrack's thresholds (the 2024 bucketing; docs/metrics.md).
inline constexpr float kStationarySpeed = 2.0f;         // m/s, the larger of the start and end speeds
inline constexpr float kStationaryDisplacement = 3.0f;  // m
inline constexpr float kStraightHeading = 0.52359878f;  // rad, pi / 6
inline constexpr float kStraightLateral = 2.5f;         // m
inline constexpr float kUTurnLongitudinal = 0.0f;       // m

// Waymo's ClassifyTrack of one ground-truth track (kSteps states) from the
// current step to its last valid state; kUnclassified when it cannot.
uint8_t classify_track(const float* x, const float* y, const float* heading, const float* vx, const float* vy,
                       const uint8_t* valid);
uint8_t classify_track(const AgentBatch& batch, int slot);

// The prediction grid: 16 points at 2 Hz, point p at future step 5 (p + 1) - 1
// (track step 15, 20, ..., 90). Waymo's horizons are points 5, 9 and 15.
inline constexpr int kWaymoPoints = 16;
inline constexpr int kWaymoStride = 5;
inline constexpr std::array<int, 3> kWaymoHorizonPoint = {5, 9, 15};

// What one object's predictions give each metric (the object's min_fde and miss
// are TrajectoryMetrics' own: they are Waymo's definitions already).
struct WaymoObjectMetrics {
  std::array<float, 3> ade{};           // min over entries of the mean 2 Hz error up to each horizon; NaN: undefined
  std::array<float, 6> confidence{};    // per entry, as given
  std::array<uint8_t, 3> hits{};        // bit k: entry k is within the scaled miss thresholds at the horizon
  uint8_t entries = 0;                  // entries evaluated (the first 6); 0: the object has no prediction
  uint8_t first_overlap = kNoOverlap;   // first 2 Hz point at which the most confident entry overlaps another agent
  static constexpr uint8_t kNoOverlap = 255;
};

// Fills out[s].waymo for every slot with out[s].scored (compute_metrics first).
// `pred` is in the world frame; `entries`, when given, is each slot's number of
// real trajectories (a submission may give fewer than pred.modes).
void compute_waymo_metrics(const AgentBatch& batch, const Prediction& pred, const uint8_t* entries, TrajectoryMetrics* out);

// A mean that ignores the order values arrive in: a sum of fixed-point integers.
__extension__ typedef __int128 ExactSum;  // GCC's and clang's 128-bit integer
class ExactMean {
 public:
  void add(double v);
  void merge(const ExactMean& o) {
    sum_ += o.sum_;
    n_ += o.n_;
  }
  uint64_t count() const { return n_; }
  double mean() const;  // NaN when empty

 private:
  ExactSum sum_ = 0;
  uint64_t n_ = 0;
};

// Waymo's average precision of one bucket's (confidence, true positive) samples
// against `objects` ground-truth objects: the PR curve sorted by confidence with
// false positives first among ties, all-points interpolated (VOC 2010+).
double average_precision(std::vector<std::pair<float, bool>> samples, uint64_t objects);

// Waymo's metric values of one group of objects at one horizon.
struct WaymoBundle {
  uint64_t objects = 0;  // objects measured (minADE's count)
  double min_ade = 0, min_fde = 0, miss_rate = 0, overlap_rate = 0, map = 0, soft_map = 0;  // NaN without objects
};

// Every object of one (model, perturbation), then its bundles.
class WaymoAccumulator {
 public:
  // `object_type`: AgentType; `trajectory_type`: classify_track of the clean ground truth.
  void add(uint8_t object_type, uint8_t trajectory_type, const TrajectoryMetrics& m);
  // [horizon] of the objects of one type (mAP: the mean of its trajectory buckets' APs).
  std::array<WaymoBundle, 3> by_object_type(AgentType type) const;
  // [horizon] of the objects of one trajectory bucket, every object type pooled (mAP: that bucket's AP).
  std::array<WaymoBundle, 3> by_trajectory_type(uint8_t trajectory_type) const;

 private:
  // The objects of one (object type, trajectory type, horizon).
  struct Cell {
    ExactMean ade, fde, miss, overlap;
    std::vector<std::pair<float, bool>> samples, soft_samples;  // mAP's and soft mAP's
    uint64_t objects = 0;                                       // objects with samples: the recall denominator
    void merge_means(const Cell& o);
  };
  // [object type][trajectory type, then unclassified][horizon]
  std::array<std::array<std::array<Cell, 3>, kTrajectoryTypeCount + 1>, kAgentTypeCount> cells_;
};

}  // namespace trajrobust
