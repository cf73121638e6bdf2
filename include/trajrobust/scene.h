// An owned, producer-side scene: what a data source (the synthetic generator,
// the WOMD or SUMO importers) fills in and the shard writer turns into columns.
// Consumers never see this type: they read shards in place (shard.h).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "trajrobust/types.h"

namespace trajrobust {

struct AgentTrack {
  int32_t id = 0;
  AgentType type = AgentType::kUnset;
  float width = 0, length = 0, height = 0;
  bool predict = false;     // in tracks_to_predict
  uint8_t difficulty = 0;   // tracks_to_predict difficulty (0 none, 1, 2)
  std::array<float, kSteps> x{}, y{}, z{}, heading{}, vx{}, vy{};
  std::array<uint8_t, kSteps> valid{};
};

struct MapPoint {
  float x = 0, y = 0, z = 0;
};

// A lane centre, road line or road edge is a polyline; a crosswalk, speed bump
// or driveway is a closed polygon (first point not repeated); a stop sign is one point.
struct MapFeature {
  int64_t id = 0;
  MapKind kind = MapKind::kLane;
  uint8_t subtype = 0;      // LaneType / RoadLineType / RoadEdgeType, 0 otherwise
  float speed_limit_mph = 0;  // lanes only
  std::vector<MapPoint> points;
};

// One controlled lane's state over the scene (WOMD's dynamic_map_states,
// transposed: one entry per lane instead of one list per step).
struct TrafficSignal {
  int64_t lane_id = 0;
  std::array<uint8_t, kSteps> state{};  // SignalState; kUnknown where not observed
  MapPoint stop_point;
};

struct Scene {
  std::string scenario_id;
  std::array<double, kSteps> timestamps{};
  int32_t current_step = kCurrentStep;
  int32_t sdc_index = -1;
  std::vector<AgentTrack> agents;
  std::vector<MapFeature> map;
  std::vector<TrafficSignal> signals;
};

}  // namespace trajrobust
