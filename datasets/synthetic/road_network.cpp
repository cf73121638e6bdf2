#include "datasets/synthetic/road_network.h"

#include <algorithm>
#include <cmath>
#include <optional>

namespace trajrobust::synth {

namespace {
constexpr double kMphToMps = 0.44704;
constexpr double kPointSpacing = 1.0;         // m between polyline points, like WOMD
constexpr double kMinArmLength = 100.0, kMaxArmLength = 150.0;
// Arms are long enough for the SDC, which is near the junction at the current
// step, to stay on the map for the rest of the scene.
constexpr double kArmCoverSeconds = 10.5, kArmLengthMargin = 15.0;
constexpr double kMinJunctionRadius = 10.0, kMaxJunctionRadius = 15.0;
constexpr double kCornerMargin = 1.0;         // sidewalk corner clearance
constexpr double kMaxCornerGap = 160.0 * kDegree;  // wider gaps between arms need no clearance
constexpr double kStraightTurnLimit = 45.0 * kDegree;
constexpr double kMinLaneWidth = 3.3, kMaxLaneWidth = 3.8;
constexpr double kMinMedian = 1.5, kMaxMedian = 4.0, kFreewayMaxMedian = 8.0;
constexpr double kMinBikeWidth = 1.5, kMaxBikeWidth = 2.0;
constexpr double kParkingWidth = 2.4;
constexpr double kMinArmTurn = 10.0 * kDegree, kMaxJunctionArmTurn = 40.0 * kDegree;
constexpr double kMaxPlainArmTurn = 60.0 * kDegree;
constexpr double kFreewayMinRadius = 400.0;   // keeps freeway curves drivable near the limit
constexpr double kSurfaceMinRadius = 40.0;    // of an arm's centreline; its outer lanes and sidewalks stay clear of the centre
// Bends begin anywhere in the first half of an arm, so most of them lie ahead of the
// vehicles seen in a scene rather than under their history.
constexpr double kMaxBendStartShare = 0.5;
constexpr double kMinBendLength = 20.0, kMaxBendLength = 70.0;
constexpr double kSCurveProbability = 0.35;   // of curved arms: a bend and one back the other way
constexpr double kMaxSCurveTurn = 30.0 * kDegree, kMaxSCurveGap = 30.0;
constexpr double kMinSCurveReturn = 0.6;      // the second bend turns back this share of the first or more
constexpr double kCurveZoneMerge = 10.0;      // curve caps closer than this become one zone
constexpr double kMinCrosswalkHalf = 1.5, kMaxCrosswalkHalf = 2.2, kCrosswalkGap = 1.0;
constexpr double kMinSidewalkGap = 2.0, kMaxSidewalkGap = 3.0;
constexpr double kMidblockMinS = 25.0, kMidblockMaxS = 60.0;
constexpr double kCrosswalkReach = 1.0;       // crossing test segment extends past the edges
constexpr double kNominalLateralAccel = 2.5;  // m/s² that sets curve speed caps
constexpr double kCurveCapFactor = 1.2;       // caps above limit × this are dropped
constexpr double kBumpHalfDepth = 0.6, kBumpSpeed = 3.5, kBumpZoneHalf = 1.5;
constexpr double kBumpMinS = 30.0, kBumpMaxS = 80.0;
constexpr double kStopSignS = 0.5, kStopSignKerb = 0.5;
constexpr double kDrivewayWidth = 5.0, kDrivewayDepth = 6.0, kDrivewayMinS = 15.0, kDrivewayMaxS = 90.0;
constexpr double kMinGreen = 12.0, kMaxGreen = 25.0, kYellow = 3.0, kAllRed = 1.0;
constexpr double kJunctionLaneChangeMargin = 40.0, kPlainLaneChangeMargin = 5.0;
constexpr int kMaxFeatureIdBase = 400;

// Lanes per direction: mostly one or two on surface streets.
int draw_lane_count(Rng& rng, bool freeway) {
  if (freeway) return rng.uniform_int(2, 3);
  return 1 + rng.weighted({0.45, 0.4, 0.15});
}

// Per-road attributes, shared by the two arms of a through road.
struct RoadStyle {
  int lanes_a = 1, lanes_b = 1;  // away from / towards the junction on the road's first arm
  double lane_width = 3.5, median = 0, bike_width = 0, parking_width = 0, speed_limit = 0;
  LaneType lane_type = LaneType::kSurfaceStreet;
  RoadLineType centre_line = RoadLineType::kSolidDoubleYellow;
};

RoadStyle draw_style(Rng& rng, const GeneratorConfig& cfg, bool freeway) {
  RoadStyle st;
  st.lanes_a = draw_lane_count(rng, freeway);
  st.lanes_b = rng.bernoulli(0.7) ? st.lanes_a : draw_lane_count(rng, freeway);
  st.lane_width = rng.uniform(kMinLaneWidth, kMaxLaneWidth);
  if (freeway) {
    st.lane_type = LaneType::kFreeway;
    st.speed_limit = (55 + 5 * rng.uniform_int(0, 2)) * kMphToMps;
    st.median = rng.uniform(kMinMedian, kFreewayMaxMedian);
    return st;
  }
  constexpr int kSurfaceLimitsMph[] = {25, 30, 35, 40, 45};
  st.speed_limit = kSurfaceLimitsMph[rng.weighted({0.3, 0.25, 0.25, 0.12, 0.08})] * kMphToMps;
  if (rng.bernoulli(cfg.median_probability)) st.median = rng.uniform(kMinMedian, kMaxMedian);
  if (rng.bernoulli(cfg.bike_lane_probability)) st.bike_width = rng.uniform(kMinBikeWidth, kMaxBikeWidth);
  if (rng.bernoulli(cfg.parking_probability)) st.parking_width = kParkingWidth;
  st.centre_line = rng.bernoulli(0.65) ? RoadLineType::kSolidDoubleYellow : RoadLineType::kBrokenSingleYellow;
  return st;
}

void apply_style(Arm& arm, const RoadStyle& st, bool first_arm) {
  arm.n_out = first_arm ? st.lanes_a : st.lanes_b;
  arm.n_in = first_arm ? st.lanes_b : st.lanes_a;
  arm.lane_width = st.lane_width;
  arm.median = st.median;
  arm.bike_width = st.bike_width;
  arm.parking_width = st.parking_width;
  arm.speed_limit = st.speed_limit;
  arm.lane_type = st.lane_type;
  arm.centre_line = st.centre_line;
}

std::vector<Vec2> arm_line(const Arm& arm, double offset, double s0, double s1) {
  const int n = std::max(1, static_cast<int>(std::ceil(std::abs(s1 - s0) / kPointSpacing)));
  std::vector<Vec2> pts;
  pts.reserve(static_cast<size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) pts.push_back(arm.point(s0 + (s1 - s0) * k / n, offset));
  return pts;
}

Turn classify_turn(const Arm& from, const Arm& to) {
  const double delta = wrap_angle(to.theta - (from.theta + kPi));
  if (std::abs(delta) < kStraightTurnLimit) return Turn::kStraight;
  return delta > 0 ? Turn::kLeft : Turn::kRight;
}

// Which turns each incoming lane may make, by lane count and index (0 = innermost).
bool turn_allowed(int n_in, int index, Turn turn) {
  if (n_in <= 1) return true;
  const bool inner = index == 0, outer = index == n_in - 1;
  switch (turn) {
    case Turn::kLeft: return inner;
    case Turn::kRight: return outer;
    case Turn::kStraight: return n_in == 2 || !inner;
  }
  return false;
}

class NetworkBuilder {
 public:
  NetworkBuilder(Rng& rng, const GeneratorConfig& cfg) : rng_(rng), cfg_(cfg) {}
  RoadNetwork build();

 private:
  void draw_layout();
  void draw_bends(Arm& arm, bool freeway, double max_turn, double sign);
  void size_junction();
  int add_lane(Lane lane);
  void build_arm_lanes();
  void build_connectors();
  void build_crosswalks();
  void add_speed_caps();
  void add_speed_bump();
  void emit_features();
  void add_feature(MapKind kind, uint8_t subtype, const std::vector<Vec2>& pts, float speed_mph = 0);
  int add_crosswalk(int arm, double s, bool signalised);

  Rng& rng_;
  const GeneratorConfig& cfg_;
  RoadNetwork net_;
  int64_t next_id_ = 1;
  std::vector<std::vector<Vec2>> bump_polygons_;
};

void NetworkBuilder::draw_layout() {
  const double u = rng_.uniform();
  net_.layout = u < cfg_.four_way_probability                                ? Layout::kFourWay
                : u < cfg_.four_way_probability + cfg_.t_junction_probability ? Layout::kTJunction
                                                                              : Layout::kPlainRoad;
  const bool plain = net_.layout == Layout::kPlainRoad;
  const bool freeway = plain && rng_.bernoulli(cfg_.freeway_probability);
  const int n_arms = net_.layout == Layout::kFourWay ? 4 : net_.layout == Layout::kTJunction ? 3 : 2;
  net_.control = plain ? Control::kNone
                       : rng_.bernoulli(cfg_.signalised_probability) ? Control::kSignal : Control::kAllWayStop;
  net_.arms.resize(static_cast<size_t>(n_arms));
  // Road 0 runs through arms 0 and 2 (0 and 1 on a plain road); road 1 is the cross street or stem.
  const RoadStyle major = draw_style(rng_, cfg_, freeway);
  const RoadStyle minor = draw_style(rng_, cfg_, freeway);
  const double jitter = plain ? 0.0 : cfg_.arm_angle_jitter_deg * kDegree;
  const double max_turn = plain ? kMaxPlainArmTurn : kMaxJunctionArmTurn;
  // A junction's single bends all turn the same way round it, so neighbouring arms
  // never bend towards each other and cross.
  const double pinwheel = rng_.sign();
  for (int a = 0; a < n_arms; ++a) {
    Arm& arm = net_.arms[static_cast<size_t>(a)];
    // A plain road's arms are exactly opposite so that its lanes continue straight through.
    arm.theta = plain ? a * kPi : a * (kPi / 2) + rng_.uniform(-jitter, jitter);
    const bool on_major = plain || a % 2 == 0;
    apply_style(arm, on_major ? major : minor, plain ? a == 0 : a < 2);
    arm.signal_group = on_major ? 0 : 1;
    const double min_length = arm.speed_limit * kArmCoverSeconds + kArmLengthMargin;
    arm.length = std::max(rng_.uniform(kMinArmLength, kMaxArmLength), min_length);
    if (rng_.bernoulli(cfg_.curved_arm_probability)) draw_bends(arm, freeway, max_turn, plain ? rng_.sign() : pinwheel);
  }
  net_.next_ccw.resize(static_cast<size_t>(n_arms));
  for (int a = 0; a < n_arms; ++a) net_.next_ccw[static_cast<size_t>(a)] = (a + 1) % n_arms;
  net_.sidewalk_gap = rng_.uniform(kMinSidewalkGap, kMaxSidewalkGap);
}

// One bend, or an S-curve (a bend and one back), somewhere along the arm; the arm
// runs straight before, between and after them.
void NetworkBuilder::draw_bends(Arm& arm, bool freeway, double max_turn, double sign) {
  const double min_radius = freeway ? kFreewayMinRadius : kSurfaceMinRadius;
  double s = rng_.uniform(0, kMaxBendStartShare * arm.length);
  auto bend = [&](double turn, double turn_sign) {
    const double wanted = std::max(rng_.uniform(kMinBendLength, kMaxBendLength), turn * min_radius);
    const double length = std::min(wanted, arm.length - s);
    const Bend b{s, length, turn_sign * std::min(turn / std::max(length, 1.0), 1.0 / min_radius)};
    s += length;
    return b;
  };
  if (!rng_.bernoulli(kSCurveProbability)) {
    arm.bends[0] = bend(rng_.uniform(kMinArmTurn, max_turn), sign);
    return;
  }
  const double first = rng_.uniform(kMinArmTurn, std::min(max_turn, kMaxSCurveTurn));
  const double back = first * rng_.uniform(kMinSCurveReturn, 1.0);
  const double first_sign = rng_.sign();
  arm.bends[0] = bend(first, first_sign);
  s = std::min(s + rng_.uniform(0, kMaxSCurveGap), arm.length);
  arm.bends[1] = bend(back, -first_sign);
}

// The junction must be wide enough that neighbouring arms' sidewalks meet
// beyond their crosswalks.
void NetworkBuilder::size_junction() {
  if (net_.layout == Layout::kPlainRoad) return;
  const double crosswalk_half = rng_.uniform(kMinCrosswalkHalf, kMaxCrosswalkHalf);
  net_.walk_start = -(crosswalk_half + kCrosswalkGap);
  double radius = rng_.uniform(kMinJunctionRadius, kMaxJunctionRadius);
  const int n = static_cast<int>(net_.arms.size());
  for (int a = 0; a < n; ++a) {
    const Arm& arm_a = net_.arms[static_cast<size_t>(a)];
    const Arm& arm_b = net_.arms[static_cast<size_t>(net_.next_ccw[static_cast<size_t>(a)])];
    double gap = std::fmod(arm_b.theta - arm_a.theta + 2 * kTwoPi, kTwoPi);
    if (gap >= kMaxCornerGap) continue;
    // Intersect a's left sidewalk line with b's right sidewalk line (both radial).
    const Vec2 ta = unit(arm_a.theta), tb = unit(arm_b.theta);
    const double wa = arm_a.left_edge() + net_.sidewalk_gap, wb = arm_b.right_edge() + net_.sidewalk_gap;
    // Solve sa * ta + wa * na = sb * tb - wb * nb for the distances sa, sb along each arm.
    const Vec2 rhs = left_normal(ta) * (-wa) - left_normal(tb) * wb;
    const Vec2 c2 = -tb;
    const double det = cross(ta, c2);
    const double sa = cross(rhs, c2) / det, sb = cross(ta, rhs) / det;
    radius = std::max(radius, std::max(sa, sb) + kCornerMargin - net_.walk_start);
  }
  for (Arm& arm : net_.arms) arm.start_radius = radius;
}

int NetworkBuilder::add_lane(Lane lane) {
  lane.id = next_id_++;
  net_.lanes.push_back(std::move(lane));
  return static_cast<int>(net_.lanes.size()) - 1;
}

void NetworkBuilder::build_arm_lanes() {
  const size_t n = net_.arms.size();
  net_.in_lanes.assign(n, {});
  net_.out_lanes.assign(n, {});
  net_.bike_in.assign(n, -1);
  net_.bike_out.assign(n, -1);
  const double lc_margin = net_.layout == Layout::kPlainRoad ? kPlainLaneChangeMargin : kJunctionLaneChangeMargin;
  for (size_t a = 0; a < n; ++a) {
    const Arm& arm = net_.arms[a];
    auto make = [&](LaneRole role, int index, bool bike) {
      Lane lane;
      lane.role = role;
      lane.type = bike ? LaneType::kBikeLane : arm.lane_type;
      lane.arm = static_cast<int>(a);
      lane.index = index;
      lane.speed_limit = arm.speed_limit;
      lane.lane_change_end_margin = lc_margin;
      const double offset = bike ? arm.bike_offset(role) : arm.lane_offset(role, index);
      lane.path = role == LaneRole::kOutgoing ? Polyline(arm_line(arm, offset, 0, arm.length))
                                              : Polyline(arm_line(arm, offset, arm.length, 0));
      return add_lane(std::move(lane));
    };
    for (int i = 0; i < arm.n_out; ++i) net_.out_lanes[a].push_back(make(LaneRole::kOutgoing, i, false));
    for (int i = 0; i < arm.n_in; ++i) net_.in_lanes[a].push_back(make(LaneRole::kIncoming, i, false));
    if (arm.bike_width > 0) {
      net_.bike_out[a] = make(LaneRole::kOutgoing, arm.n_out, true);
      net_.bike_in[a] = make(LaneRole::kIncoming, arm.n_in, true);
    }
    for (const auto* group : {&net_.out_lanes[a], &net_.in_lanes[a]})
      for (size_t i = 0; i < group->size(); ++i) {
        Lane& lane = net_.lanes[static_cast<size_t>((*group)[i])];
        if (i > 0) lane.left = (*group)[i - 1];
        if (i + 1 < group->size()) lane.right = (*group)[i + 1];
      }
  }
}

void NetworkBuilder::build_connectors() {
  auto link = [&](int from, int to) {
    net_.lanes[static_cast<size_t>(from)].successors.push_back(to);
    net_.lanes[static_cast<size_t>(to)].predecessors.push_back(from);
  };
  if (net_.layout == Layout::kPlainRoad) {
    // Incoming lanes of one arm end exactly where the other arm's outgoing lanes start.
    for (size_t a = 0; a < 2; ++a) {
      const size_t b = 1 - a;
      for (size_t i = 0; i < net_.in_lanes[a].size(); ++i) link(net_.in_lanes[a][i], net_.out_lanes[b][i]);
      if (net_.bike_in[a] >= 0) link(net_.bike_in[a], net_.bike_out[b]);
    }
    return;
  }
  const int n = static_cast<int>(net_.arms.size());
  auto connect = [&](int from, int to, int a, Turn turn) {
    const Lane& in = net_.lanes[static_cast<size_t>(from)];
    const Lane& out = net_.lanes[static_cast<size_t>(to)];
    const Pose2 p0 = in.path.at(in.path.length()), p1 = out.path.at(0);
    Lane c;
    c.role = LaneRole::kConnector;
    c.type = in.bike() ? LaneType::kBikeLane : LaneType::kSurfaceStreet;
    c.arm = a;
    c.index = in.index;
    c.turn = turn;
    c.speed_limit = std::min(in.speed_limit, out.speed_limit);
    c.signalised = net_.control == Control::kSignal;
    c.stop_controlled = net_.control == Control::kAllWayStop;
    c.path = smooth_connection(p0.p, p0.t, p1.p, p1.t, kPointSpacing);
    const int id = add_lane(std::move(c));
    link(from, id);
    link(id, to);
  };
  for (int a = 0; a < n; ++a) {
    const Arm& arm = net_.arms[static_cast<size_t>(a)];
    for (int i = 0; i < arm.n_in; ++i) {
      std::vector<std::pair<int, Turn>> targets, fallback;
      for (int b = 0; b < n; ++b) {
        if (b == a) continue;
        const Turn turn = classify_turn(arm, net_.arms[static_cast<size_t>(b)]);
        fallback.emplace_back(b, turn);
        if (turn_allowed(arm.n_in, i, turn)) targets.emplace_back(b, turn);
      }
      // A lane whose turns do not exist here (a T-junction's stem) may make any existing turn.
      if (targets.empty()) targets = fallback;
      for (const auto& [b, turn] : targets) {
        const int n_out = net_.arms[static_cast<size_t>(b)].n_out;
        const int j = turn == Turn::kLeft ? 0 : turn == Turn::kRight ? n_out - 1 : std::min(i, n_out - 1);
        connect(net_.in_lanes[static_cast<size_t>(a)][static_cast<size_t>(i)],
                net_.out_lanes[static_cast<size_t>(b)][static_cast<size_t>(j)], a, turn);
      }
    }
    // Bike lanes go straight or right, into a bike lane where the other arm has one.
    if (net_.bike_in[static_cast<size_t>(a)] < 0) continue;
    for (int b = 0; b < n; ++b) {
      if (b == a) continue;
      const Turn turn = classify_turn(arm, net_.arms[static_cast<size_t>(b)]);
      if (turn == Turn::kLeft) continue;
      const int target = net_.bike_out[static_cast<size_t>(b)] >= 0 ? net_.bike_out[static_cast<size_t>(b)]
                                                                    : net_.out_lanes[static_cast<size_t>(b)].back();
      connect(net_.bike_in[static_cast<size_t>(a)], target, a, turn);
    }
  }
}

int NetworkBuilder::add_crosswalk(int arm_index, double s, bool signalised) {
  const Arm& arm = net_.arms[static_cast<size_t>(arm_index)];
  Crosswalk cw;
  cw.arm = arm_index;
  cw.s = s;
  cw.signalised = signalised;
  cw.half_depth = net_.layout == Layout::kPlainRoad ? kMinCrosswalkHalf : -net_.walk_start - kCrosswalkGap;
  const int index = static_cast<int>(net_.crosswalks.size());
  net_.crosswalks.push_back(cw);
  // Record where each lane crosses it, so vehicles can yield to pedestrians.
  const double from = arm.left_edge() + kCrosswalkReach, to = -(arm.right_edge() + kCrosswalkReach);
  const Vec2 a = arm.point(s, from), b = arm.point(s, to);
  for (Lane& lane : net_.lanes)
    if (const auto hit = first_crossing(lane.path, a, b))
      lane.crossings.push_back({index, hit->first, from + (to - from) * hit->second});
  return index;
}

void NetworkBuilder::build_crosswalks() {
  const size_t n = net_.arms.size();
  net_.junction_crosswalk.assign(n, -1);
  net_.midblock_crosswalk.assign(n, -1);
  net_.corner_walks.assign(n, Polyline());
  if (net_.layout != Layout::kPlainRoad) {
    for (size_t a = 0; a < n; ++a) {
      net_.junction_crosswalk[a] =
          add_crosswalk(static_cast<int>(a), net_.walk_start, net_.control == Control::kSignal);
      const int b = net_.next_ccw[a];
      const Arm& arm_a = net_.arms[a];
      const Arm& arm_b = net_.arms[static_cast<size_t>(b)];
      const Vec2 p0 = arm_a.point(net_.walk_start, net_.sidewalk_offset(static_cast<int>(a), +1));
      const Vec2 p1 = arm_b.point(net_.walk_start, net_.sidewalk_offset(b, -1));
      net_.corner_walks[a] = smooth_connection(p0, -arm_a.frame(net_.walk_start).t, p1,
                                               arm_b.frame(net_.walk_start).t, kPointSpacing);
    }
  } else if (net_.arms[0].lane_type != LaneType::kFreeway && rng_.bernoulli(cfg_.midblock_crosswalk_probability)) {
    const int a = rng_.uniform_int(0, 1);
    net_.midblock_crosswalk[static_cast<size_t>(a)] = add_crosswalk(a, rng_.uniform(kMidblockMinS, kMidblockMaxS), false);
  }
}

// A speed cap over each stretch of a lane where its curvature would push the lateral
// acceleration at the cap above the nominal one: drivers brake for the bend ahead,
// not for the whole lane.
void NetworkBuilder::add_speed_caps() {
  for (Lane& lane : net_.lanes) {
    const std::vector<double> k = lane.path.curvatures();
    const double limit = lane.speed_limit * kCurveCapFactor;
    std::optional<SpeedZone> zone;
    for (size_t i = 0; i < k.size(); ++i) {
      if (k[i] <= 0) continue;
      const double v = std::sqrt(kNominalLateralAccel / k[i]);
      if (v >= limit) continue;
      const double s = lane.path.s_at_vertex(i);
      if (zone && s - zone->s_end > kCurveZoneMerge) {
        lane.zones.push_back(*zone);
        zone.reset();
      }
      if (!zone) zone = SpeedZone{s, s, v};
      zone->s_end = s;
      zone->v_max = std::min(zone->v_max, v);
    }
    if (zone) lane.zones.push_back(*zone);
  }
}

void NetworkBuilder::add_speed_bump() {
  if (net_.arms[0].lane_type == LaneType::kFreeway || !rng_.bernoulli(cfg_.speed_bump_probability)) return;
  const int a = rng_.uniform_int(0, static_cast<int>(net_.arms.size()) - 1);
  const Arm& arm = net_.arms[static_cast<size_t>(a)];
  const double s = rng_.uniform(kBumpMinS, std::min(kBumpMaxS, arm.length - kBumpMinS));
  if (const int cw = net_.midblock_crosswalk[static_cast<size_t>(a)];
      cw >= 0 && std::abs(net_.crosswalks[static_cast<size_t>(cw)].s - s) < kBumpMinS / 2)
    return;
  const double l = arm.left_edge(), r = -arm.right_edge();
  bump_polygons_.push_back({arm.point(s - kBumpHalfDepth, r), arm.point(s + kBumpHalfDepth, r),
                            arm.point(s + kBumpHalfDepth, l), arm.point(s - kBumpHalfDepth, l)});
  for (Lane& lane : net_.lanes)
    if (const auto hit = first_crossing(lane.path, arm.point(s, l), arm.point(s, r)))
      lane.zones.push_back({hit->first - kBumpZoneHalf, hit->first + kBumpZoneHalf, kBumpSpeed});
}

void NetworkBuilder::add_feature(MapKind kind, uint8_t subtype, const std::vector<Vec2>& pts, float speed_mph) {
  MapFeature f;
  f.id = next_id_++;
  f.kind = kind;
  f.subtype = subtype;
  f.speed_limit_mph = speed_mph;
  f.points.reserve(pts.size());
  for (const Vec2& p : pts) f.points.push_back({static_cast<float>(p.x), static_cast<float>(p.y), 0.0f});
  net_.features.push_back(std::move(f));
}

void NetworkBuilder::emit_features() {
  auto u8 = [](auto e) { return static_cast<uint8_t>(e); };
  for (const Lane& lane : net_.lanes) {
    MapFeature f;
    f.id = lane.id;
    f.kind = MapKind::kLane;
    f.subtype = u8(lane.type);
    f.speed_limit_mph = static_cast<float>(std::round(lane.speed_limit / kMphToMps));
    for (const Vec2& p : lane.path.points()) f.points.push_back({static_cast<float>(p.x), static_cast<float>(p.y), 0.0f});
    net_.features.push_back(std::move(f));
  }
  const bool plain = net_.layout == Layout::kPlainRoad;
  for (size_t a = 0; a < net_.arms.size(); ++a) {
    const Arm& arm = net_.arms[a];
    auto line = [&](MapKind kind, uint8_t subtype, double offset) {
      add_feature(kind, subtype, arm_line(arm, offset, 0, arm.length));
    };
    const double m = arm.median / 2, w = arm.lane_width;
    if (arm.median > 0) {
      line(MapKind::kRoadEdge, u8(RoadEdgeType::kMedian), m);
      line(MapKind::kRoadEdge, u8(RoadEdgeType::kMedian), -m);
    } else {
      line(MapKind::kRoadLine, u8(arm.centre_line), 0);
    }
    for (int k = 1; k < arm.n_out; ++k) line(MapKind::kRoadLine, u8(RoadLineType::kBrokenSingleWhite), -(m + k * w));
    for (int k = 1; k < arm.n_in; ++k) line(MapKind::kRoadLine, u8(RoadLineType::kBrokenSingleWhite), m + k * w);
    if (arm.bike_width > 0) {
      line(MapKind::kRoadLine, u8(RoadLineType::kSolidSingleWhite), -(m + arm.n_out * w));
      line(MapKind::kRoadLine, u8(RoadLineType::kSolidSingleWhite), m + arm.n_in * w);
    }
    line(MapKind::kRoadEdge, u8(RoadEdgeType::kBoundary), -arm.right_edge());
    line(MapKind::kRoadEdge, u8(RoadEdgeType::kBoundary), arm.left_edge());
    if (!plain) {  // kerb return around the corner to the next arm
      const Arm& next = net_.arms[static_cast<size_t>(net_.next_ccw[a])];
      const Polyline corner = smooth_connection(arm.point(0, arm.left_edge()), -arm.frame(0).t,
                                                next.point(0, -next.right_edge()), next.frame(0).t, kPointSpacing);
      add_feature(MapKind::kRoadEdge, u8(RoadEdgeType::kBoundary), corner.points());
    }
    if (net_.control == Control::kAllWayStop)
      add_feature(MapKind::kStopSign, 0, {arm.point(kStopSignS, arm.left_edge() + kStopSignKerb)});
    for (int side : {+1, -1}) {
      if (!rng_.bernoulli(cfg_.driveway_probability)) continue;
      const double s = rng_.uniform(kDrivewayMinS, std::min(kDrivewayMaxS, arm.length - kDrivewayMinS));
      const double e0 = side > 0 ? arm.left_edge() : -arm.right_edge(), e1 = e0 + side * kDrivewayDepth;
      const double h = kDrivewayWidth / 2;
      add_feature(MapKind::kDriveway, 0,
                  {arm.point(s - h, e0), arm.point(s + h, e0), arm.point(s + h, e1), arm.point(s - h, e1)});
    }
  }
  for (const Crosswalk& cw : net_.crosswalks) {
    const Arm& arm = net_.arms[static_cast<size_t>(cw.arm)];
    const double half = cw.half_depth;
    const double l = arm.left_edge(), r = -arm.right_edge();
    add_feature(MapKind::kCrosswalk, 0,
                {arm.point(cw.s - half, r), arm.point(cw.s + half, r), arm.point(cw.s + half, l), arm.point(cw.s - half, l)});
  }
  for (const auto& poly : bump_polygons_) add_feature(MapKind::kSpeedBump, 0, poly);
}

RoadNetwork NetworkBuilder::build() {
  next_id_ = rng_.uniform_int(1, kMaxFeatureIdBase);
  draw_layout();
  size_junction();
  build_arm_lanes();
  build_connectors();
  build_crosswalks();
  add_speed_caps();
  add_speed_bump();
  emit_features();
  if (net_.control == Control::kSignal) {
    net_.plan.green = {rng_.uniform(kMinGreen, kMaxGreen), rng_.uniform(kMinGreen, kMaxGreen)};
    net_.plan.yellow = kYellow;
    net_.plan.all_red = kAllRed;
    net_.plan.offset = rng_.uniform(0, net_.plan.cycle());
  }
  return std::move(net_);
}

}  // namespace

Pose2 Arm::frame(double s) const {
  constexpr double kStraightCurvature = 1e-9;
  Vec2 p = unit(theta) * start_radius;
  double h = theta, done = 0;
  if (s > 0)
    for (const Bend& b : bends) {
      if (b.length <= 0) continue;
      if (s <= b.s_begin) break;
      p = p + unit(h) * (b.s_begin - done);
      const double len = std::min(s, b.s_begin + b.length) - b.s_begin;
      if (std::abs(b.curvature) < kStraightCurvature) {
        p = p + unit(h) * len;
      } else {
        const double h1 = h + b.curvature * len;
        p = p + Vec2{(std::sin(h1) - std::sin(h)) / b.curvature, -(std::cos(h1) - std::cos(h)) / b.curvature};
        h = h1;
      }
      done = b.s_begin + len;
    }
  return {p + unit(h) * (s - done), unit(h)};
}

double Arm::lane_offset(LaneRole role, int index) const {
  const double o = median / 2 + (index + 0.5) * lane_width;
  return role == LaneRole::kOutgoing ? -o : o;
}

double Arm::bike_offset(LaneRole role) const {
  const double o = median / 2 + (role == LaneRole::kOutgoing ? n_out : n_in) * lane_width + bike_width / 2;
  return role == LaneRole::kOutgoing ? -o : o;
}

double Arm::parking_offset(LaneRole role) const {
  const double o = median / 2 + (role == LaneRole::kOutgoing ? n_out : n_in) * lane_width + bike_width +
                   parking_width / 2;
  return role == LaneRole::kOutgoing ? -o : o;
}

double SignalPlan::phase_time(int group, double t) const {
  const double c = cycle();
  double tau = std::fmod(t + offset, c);
  if (tau < 0) tau += c;
  return group == 0 ? tau : tau - (green[0] + yellow + all_red);
}

Light SignalPlan::light(int group, double t) const {
  const double rel = phase_time(group, t);
  const double g = green[static_cast<size_t>(group)];
  if (rel >= 0 && rel < g) return Light::kGreen;
  if (rel >= g && rel < g + yellow) return Light::kYellow;
  return Light::kRed;
}

double SignalPlan::green_remaining(int group, double t) const {
  const double rel = phase_time(group, t);
  const double g = green[static_cast<size_t>(group)];
  return rel >= 0 && rel < g ? g - rel : 0.0;
}

int RoadNetwork::opposite_arm(int arm) const {
  constexpr double kOppositeTolerance = 45.0 * kDegree;
  for (size_t b = 0; b < arms.size(); ++b)
    if (static_cast<int>(b) != arm &&
        std::abs(wrap_angle(arms[b].theta - arms[static_cast<size_t>(arm)].theta - kPi)) < kOppositeTolerance)
      return static_cast<int>(b);
  return -1;
}

int RoadNetwork::prev_cw(int arm) const {
  for (size_t b = 0; b < next_ccw.size(); ++b)
    if (next_ccw[b] == arm) return static_cast<int>(b);
  return -1;
}

RoadNetwork build_road_network(Rng& rng, const GeneratorConfig& config) {
  return NetworkBuilder(rng, config).build();
}

}  // namespace trajrobust::synth
