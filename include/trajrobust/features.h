// Model features built from a ModelInput: the one place each model's input
// encoding is defined, shared by training, the engine and the torch backend.
#pragma once

#include <limits>

#include "trajrobust/model_config.h"
#include "trajrobust/model_input.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {

// [kHistorySteps][c.num_features()] for one target, in the order of the
// architecture's "features" list (x, y, heading, vx, vy, width, length, valid,
// type_<agent type> one-hot); zeros at invalid steps but for the type.
void lstm_features(const ModelInput& in, int slot, const LstmConfig& c, float* out);

// The target's position at its last observation, in its agent frame (the LSTM decoder's start).
void last_position(const ModelInput& in, int slot, float& x, float& y);

// Ground-truth future in the target's agent frame, for training: [kFutureSteps] each.
void future_in_frame(const ModelInput& in, int slot, float* x, float* y, float* valid);

}  // namespace trajrobust

namespace trajrobust {

// MultiPath++'s inputs for one target (sets padded to the configured maxima).
inline constexpr int kMpTargetFeatures = 18;  // x, y, cos, sin, speed, w, l, valid, type(5), dx, dy, dheading, dspeed, dvalid
inline constexpr int kMpStateFeatures = 13;   // the first 13: the state LSTM's input
inline constexpr int kMpAgentFeatures = 16;   // x, y, cos, sin, vx, vy, w, l, type(5), observed share, dx, dy
inline constexpr int kMpSegmentFeatures = 31; // x0, y0, x1, y1, cos, sin, length, roadgraph type(21), signal(3)

struct MultipathInputs {
  std::vector<float> target;    // [kHistorySteps][kMpTargetFeatures]
  std::vector<float> agents;    // [max_agents][kMpAgentFeatures]
  std::vector<float> segments;  // [max_segments][kMpSegmentFeatures]
  int n_agents = 0, n_segments = 0;
};

// A road segment near a target: consecutive points (point, point_end) of map
// feature `feature` (shard rows), in the target's agent frame, at squared
// distance d2 from the target.
struct NearSegment {
  float d2, x0, y0, x1, y1;
  uint32_t feature, point, point_end;
};
// How the segments within the radius are found: the Embree BVH of the scene's
// road (default), or a scan over every point pair of the map (the reference).
enum class SegmentQuery { kEmbree, kScan };
// Every segment (a one-point feature is a zero-length one) of a surviving map
// feature within `radius` of the target, nearest first, ties by (feature,
// point), at most `limit` of them (the nearest). Both queries apply the same
// exact distance test, so they agree.
void nearest_segments(const ModelInput& in, int slot, float radius, SegmentQuery query, std::vector<NearSegment>& out,
                      std::size_t limit = std::numeric_limits<std::size_t>::max());

// `ctx` is rebuilt for the target. Agents: the nearest max_agents by distance at
// their last observation; segments: the nearest max_segments within the radius.
void multipath_features(const ModelInput& in, int slot, const MultipathConfig& c, SceneContext& ctx, MultipathInputs& out,
                        SegmentQuery query = SegmentQuery::kEmbree);

}  // namespace trajrobust
