#include "trajrobust/raster.h"

namespace trajrobust::raster {

int roadgraph_type(MapKind kind, uint8_t subtype) {
  // WOMD tf.Example roadgraph_samples/type: 1-3 lane centres, 6-13 road lines,
  // 15-16 road edges, 17 stop sign, 18 crosswalk, 19 speed bump, 20 driveway.
  switch (kind) {
    case MapKind::kLane: return subtype >= 1 && subtype <= 3 ? subtype : 0;
    case MapKind::kRoadLine: return subtype >= 1 && subtype <= 8 ? 5 + subtype : 0;
    case MapKind::kRoadEdge: return subtype == 2 ? 16 : 15;
    case MapKind::kStopSign: return 17;
    case MapKind::kCrosswalk: return 18;
    case MapKind::kSpeedBump: return 19;
    case MapKind::kDriveway: return 20;
  }
  return 0;
}

int road_priority(int t) {
  if (t >= 6 && t <= 13) return 3;  // road lines
  switch (t) {
    case 15:
    case 16: return 4;  // road edges
    case 17: return 5;  // stop signs
    case 18:
    case 19: return 2;  // crosswalks, speed bumps
    case 20: return 1;  // driveways
    default: return 0;  // lanes, unknown
  }
}

Rgb road_colour(int t) {
  // Distinct, deterministic colours: a walk around the hue circle at fixed
  // saturation and value, so types stay apart in all three channels.
  if (t <= 0 || t >= kRoadTypes) return {0.2f, 0.2f, 0.2f};
  const float h = static_cast<float>((t * 7) % kRoadTypes) / static_cast<float>(kRoadTypes) * 6.f;
  const int sector = static_cast<int>(h) % 6;
  const float f = h - static_cast<float>(static_cast<int>(h));
  constexpr float v = 0.9f, s = 0.7f;
  const float p = v * (1 - s), q = v * (1 - s * f), u = v * (1 - s * (1 - f));
  switch (sector) {
    case 0: return {v, u, p};
    case 1: return {q, v, p};
    case 2: return {p, v, u};
    case 3: return {p, q, v};
    case 4: return {u, p, v};
    default: return {v, p, q};
  }
}

bool signal_colour(SignalState state, Rgb& out) {
  switch (state) {
    case SignalState::kStop:
    case SignalState::kArrowStop:
    case SignalState::kFlashingStop: out = {1.f, 0.f, 0.f}; return true;
    case SignalState::kCaution:
    case SignalState::kArrowCaution:
    case SignalState::kFlashingCaution: out = {1.f, 1.f, 0.f}; return true;
    case SignalState::kGo:
    case SignalState::kArrowGo: out = {0.f, 1.f, 0.f}; return true;
    case SignalState::kUnknown: return false;
  }
  return false;
}

}  // namespace trajrobust::raster
