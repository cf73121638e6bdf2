// What `trajrobust info --behaviour` reports: the statistics of the targets'
// ground truth that decide how much the map and the history tell about the
// future, for any dataset (generated, SUMO, imported WOMD), so that a
// synthetic world can be compared with real records. Every definition and
// threshold: docs/datasets.md ("Behaviour statistics").
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "trajrobust/types.h"
#include "trajrobust/waymo_metrics.h"  // TrajectoryType, classify_track: one bucketing for metrics and statistics

namespace trajrobust {

// A fixed-bin histogram: order-free to fill and to merge, quantiles to a bin.
class Histogram {
 public:
  Histogram(float lo, float hi, float width);
  void add(float v);
  void merge(const Histogram& o);
  uint64_t count() const { return n_; }
  // The q-quantile (0..1), as the midpoint of the bin it falls in (the range's
  // ends for values outside it); NaN when empty.
  double quantile(double q) const;

 private:
  float lo_, width_;
  std::vector<uint64_t> bins_;  // [0]: below lo, [last]: at or above hi
  uint64_t n_ = 0;
};

struct BehaviourThresholds {
  static constexpr float kMovingSpeed = 1.0f;              // m/s at the current step (a walker's pace counts)
  static constexpr float kStopSpeed = 0.5f;                // m/s: stopped
  static constexpr float kControlRadius = 10.0f;           // m from a stop sign or a signal's stop point
  static constexpr float kStraightHistory = 0.08726646f;   // rad (5 degrees) over the history's last second
  static constexpr float kSteadyHistory = 0.5f;            // m/s of speed lost over the history's last second
  static constexpr float kJunctionRadius = 3.0f;           // m from a fork point
  static constexpr float kJunctionBeyond = 10.0f;          // m past it by the last valid state
  static constexpr int kAccelHalfSpan = 5;                 // steps: acceleration over 1 s, centred
  static constexpr int kOffsetStride = 5;                  // steps: lane offsets at 2 Hz
};

// The targets (tracks to predict) of one agent type.
struct TypeBehaviour {
  uint64_t targets = 0;
  std::array<uint64_t, kTrajectoryTypeCount + 1> trajectory_types{};  // Waymo's buckets; [8]: unclassified
  uint64_t turning = 0;          // left, right, left U-turn, right U-turn
  uint64_t turning_late = 0;     // ... whose heading changed < 5 deg over the history's last second
  uint64_t moving = 0;           // valid and at least kMovingSpeed at the current step
  uint64_t stopping = 0;         // moving, and stopped at some valid future step
  uint64_t stopping_late = 0;    // ... whose speed fell < kSteadyHistory over the history's last second
  uint64_t stopping_at_control = 0;  // ... within kControlRadius of a stop sign or of a signal in a stop state then
  uint64_t through_junction = 0;     // a future state within kJunctionRadius of a fork, the last kJunctionBeyond past it
  Histogram speed{0.f, 40.f, 0.1f};        // m/s, every valid step
  Histogram accel{-10.f, 10.f, 0.05f};     // m/s^2, change of speed over 1 s
  Histogram lane_offset{0.f, 20.f, 0.02f}; // m to the nearest lane centreline, valid 2 Hz steps

  void merge(const TypeBehaviour& o);
};

struct BehaviourSummary {
  uint64_t scenes = 0, scenes_with_lanes = 0, scenes_with_controls = 0;  // controls: a stop sign or a signal
  std::array<TypeBehaviour, kAgentTypeCount> by_type;
  TypeBehaviour all() const;  // every type pooled

  std::string to_json() const;
  std::string to_text() const;
};

// Opens every shard fully verified (throws on the first defect) and measures its targets.
BehaviourSummary summarize_behaviour(const std::vector<std::string>& shard_paths);

}  // namespace trajrobust
