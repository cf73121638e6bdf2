// The road network of one scene: arms around a junction (or a plain road),
// the lane graph the simulation drives on, crosswalks and sidewalks for
// pedestrians, the signal plan, and the WOMD map features it all emits.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "datasets/synthetic/generator.h"
#include "datasets/synthetic/geometry.h"
#include "datasets/synthetic/rng.h"
#include "trajrobust/scene.h"

namespace trajrobust::synth {

enum class Layout : uint8_t { kFourWay, kTJunction, kPlainRoad };
enum class Control : uint8_t { kNone, kSignal, kAllWayStop };
enum class Turn : uint8_t { kStraight, kLeft, kRight };
enum class LaneRole : uint8_t { kIncoming, kOutgoing, kConnector };
enum class Light : uint8_t { kGreen, kYellow, kRed };

// One road leaving the junction. s runs outward from the junction boundary;
// lateral offsets are measured to the left of the outward direction, so
// outgoing lanes (right-hand traffic) have negative offsets.
// A stretch of constant curvature on an arm; the arm runs straight between its bends.
struct Bend {
  double s_begin = 0, length = 0;
  double curvature = 0;  // 1/m, positive turning left (counter-clockwise) going outward
};

struct Arm {
  double theta = 0;         // outward direction at the junction boundary
  std::array<Bend, 2> bends{};  // in order of s, not overlapping; unused ones have length 0
  double start_radius = 0;  // junction centre to s = 0
  double length = 0;
  int n_out = 1, n_in = 1;
  double lane_width = 3.5, median = 0, bike_width = 0, parking_width = 0;
  double speed_limit = 0;  // m/s
  LaneType lane_type = LaneType::kSurfaceStreet;
  RoadLineType centre_line = RoadLineType::kSolidDoubleYellow;
  int signal_group = 0;

  // Centreline pose at s, straight between and beyond the bends; s < 0 extends
  // straight into the junction.
  Pose2 frame(double s) const;
  double total_turn() const { return bends[0].curvature * bends[0].length + bends[1].curvature * bends[1].length; }
  Vec2 point(double s, double offset) const {
    const Pose2 f = frame(s);
    return f.p + left_normal(f.t) * offset;
  }
  double lane_offset(LaneRole role, int index) const;
  double bike_offset(LaneRole role) const;
  double parking_offset(LaneRole role) const;
  double left_edge() const { return median / 2 + n_in * lane_width + bike_width + parking_width; }
  double right_edge() const { return median / 2 + n_out * lane_width + bike_width + parking_width; }
};

// Where a lane crosses a crosswalk: arc length on the lane, lateral offset on the crosswalk's arm.
struct Crossing {
  int crosswalk = -1;
  double s = 0, offset = 0;
};

// A stretch of lane with a speed cap (curves, speed bumps).
struct SpeedZone {
  double s_begin = 0, s_end = 0, v_max = 0;
};

struct Lane {
  int64_t id = 0;
  Polyline path;
  LaneRole role = LaneRole::kIncoming;
  LaneType type = LaneType::kSurfaceStreet;
  int arm = -1;     // connectors: the arm they come from
  int index = 0;    // 0 = innermost lane of its direction
  Turn turn = Turn::kStraight;
  double speed_limit = 0;  // m/s
  std::vector<int> successors, predecessors;
  int left = -1, right = -1;  // same-direction neighbours for lane changes
  bool signalised = false, stop_controlled = false;
  double lane_change_end_margin = 0;  // no lane change this close to the lane end
  std::vector<Crossing> crossings;
  std::vector<SpeedZone> zones;
  bool bike() const { return type == LaneType::kBikeLane; }
};

struct Crosswalk {
  int arm = -1;
  double s = 0;                        // arm s of the crosswalk centre
  double half_depth = 0;               // along the arm
  bool signalised = false;
};

// Fixed-time two-group plan: group 0 green, yellow, all-red, then group 1.
struct SignalPlan {
  std::array<double, 2> green{20, 20};
  double yellow = 3, all_red = 1, offset = 0;
  double cycle() const { return green[0] + green[1] + 2 * (yellow + all_red); }
  Light light(int group, double t) const;
  double green_remaining(int group, double t) const;  // 0 unless green

 private:
  double phase_time(int group, double t) const;
};

struct RoadNetwork {
  Layout layout = Layout::kPlainRoad;
  Control control = Control::kNone;
  std::vector<Arm> arms;
  std::vector<int> next_ccw;  // neighbouring arm counter-clockwise
  std::vector<Lane> lanes;
  std::vector<std::vector<int>> in_lanes, out_lanes;  // per arm, innermost first (no bike lanes)
  std::vector<int> bike_in, bike_out;                 // per arm, -1 if none
  std::vector<Crosswalk> crosswalks;
  std::vector<int> junction_crosswalk, midblock_crosswalk;  // per arm, -1 if none
  // corner_walks[a]: from arm a's left sidewalk to next_ccw[a]'s right sidewalk (empty on plain roads).
  std::vector<Polyline> corner_walks;
  double sidewalk_gap = 2.5;  // sidewalk centre beyond the road edge
  double walk_start = 0;      // arm s where sidewalks meet the junction
  SignalPlan plan;
  std::vector<MapFeature> features;  // local frame, z = 0

  int opposite_arm(int arm) const;
  int prev_cw(int arm) const;
  double sidewalk_offset(int arm, int side) const {  // side +1 left, -1 right
    return side > 0 ? arms[arm].left_edge() + sidewalk_gap : -(arms[arm].right_edge() + sidewalk_gap);
  }
  int signal_group(const Lane& lane) const { return arms[lane.arm].signal_group; }
};

RoadNetwork build_road_network(Rng& rng, const GeneratorConfig& config);

}  // namespace trajrobust::synth
