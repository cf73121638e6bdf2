// A target's context in its agent frame: the other agents' histories and the
// map features, after the perturbation's filters (missing_road, map_dropout,
// agent_removal). Built per target by the models that read context; reused
// across targets by calling build() again (buffers are kept).
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "trajrobust/aligned.h"
#include "trajrobust/model_input.h"

namespace trajrobust {

class SceneContext {
 public:
  // Other agents valid at some history step and, if `radius` is finite, within
  // `radius` metres of the target at their last valid history step; map features
  // with at least one point within `radius` (none when `with_map` is false: the
  // Embree road index serves the map instead).
  // Of `in` the agents read only the batch, the target's frame and frame
  // heading, and keep_other_agent (the raster's same_other_agents relies on it).
  void build(const ModelInput& in, int slot, float radius = std::numeric_limits<float>::infinity(), bool with_map = true);

  // Other agents: [agents][kHistorySteps], agent frame.
  int num_agents() const { return static_cast<int>(agent_row.size()); }
  std::vector<uint32_t> agent_row;  // shard rows
  std::vector<uint8_t> agent_type;
  std::vector<float> agent_width, agent_length;
  AlignedVector<float> ax, ay, aheading, avx, avy;
  AlignedVector<uint8_t> avalid;
  std::size_t at(int agent, int step) const { return static_cast<std::size_t>(agent) * kHistorySteps + step; }

  // Map features: CSR over points, agent frame.
  int num_features() const { return static_cast<int>(feature_row.size()); }
  std::vector<uint32_t> feature_row;  // shard rows
  std::vector<uint8_t> feature_kind, feature_subtype;
  std::vector<uint32_t> point_offsets;  // num_features + 1
  AlignedVector<float> px, py;
};

// The state at the scene's current step of the last signal controlling map
// feature `feature_row` (a shard row) that has a known state; kUnknown if none.
SignalState current_signal(const SceneView& view, uint32_t feature_row);

}  // namespace trajrobust
