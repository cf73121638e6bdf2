#include "datasets/synthetic/pedestrian_sim.h"

#include <algorithm>
#include <cmath>

namespace trajrobust::synth {

namespace {
constexpr double kDt = kStepSeconds;
constexpr double kPointSpacing = 1.0;
constexpr double kPlainRoadPedestrianShare = 0.35;  // plain roads see fewer pedestrians
constexpr double kStartSpreadMean = 18.0;           // m from the junction, exponential
constexpr double kMaxStartDistance = 70.0;
constexpr double kEndMargin = 5.0;
constexpr double kStandingProbability = 0.12;
constexpr double kInwardProbability = 0.6;
constexpr double kMidblockCrossProbability = 0.6;
constexpr double kJunctionCrossProbability = 0.55;
constexpr double kSecondActionProbability = 0.4;
constexpr double kMinSpeed = 1.0, kMaxSpeed = 1.6;
constexpr double kMaxLateral = 0.7;             // spread across the sidewalk width
constexpr double kMinSway = 0.01, kMaxSway = 0.02;  // m of lateral body sway
constexpr double kMinSwayRate = 5.0, kMaxSwayRate = 6.5;  // rad/s, about half the step rate
constexpr double kAccel = 1.0;                  // m/s², starting and stopping
constexpr double kDecisionDistance = 3.0;       // decide whether to cross this close to the kerb
constexpr double kWalkTimeShare = 0.6;          // start if this share of the crossing fits the green
constexpr double kMovingSpeed = 0.2;
constexpr double kStandingWobble = 0.05;        // rad
constexpr double kMinLength = 0.5, kMaxLength = 0.9, kMinHeight = 1.5, kMaxHeight = 1.9;
}  // namespace

// Concatenates sidewalk stretches, corners and crossings into one walking path.
class PedestrianSim::PathBuilder {
 public:
  void add(const std::vector<Vec2>& pts) {
    for (const Vec2& p : pts) {
      if (!pts_.empty()) {
        const double d = norm(p - pts_.back());
        if (d <= 1e-6) continue;
        length_ += d;
      }
      pts_.push_back(p);
    }
  }
  double length() const { return length_; }
  Polyline build() const { return Polyline(pts_); }

 private:
  std::vector<Vec2> pts_;
  double length_ = 0;
};

namespace {
std::vector<Vec2> straight_points(const Arm& arm, double s0, double o0, double s1, double o1) {
  const double span = std::max(std::abs(s1 - s0), std::abs(o1 - o0));
  const int n = std::max(1, static_cast<int>(std::ceil(span / kPointSpacing)));
  std::vector<Vec2> pts;
  for (int k = 0; k <= n; ++k) {
    const double f = static_cast<double>(k) / n;
    pts.push_back(arm.point(s0 + (s1 - s0) * f, o0 + (o1 - o0) * f));
  }
  return pts;
}
}  // namespace

PedestrianSim::PedestrianSim(const RoadNetwork& net, Rng& rng, const GeneratorConfig& config,
                             std::vector<TruthTrack>& truth)
    : net_(net), rng_(rng), users_(net.crosswalks.size()) {
  if (net.arms[0].lane_type == LaneType::kFreeway) return;
  int count = rng.uniform_int(0, config.max_pedestrians);
  if (net.layout == Layout::kPlainRoad) count = static_cast<int>(count * kPlainRoadPedestrianShare);
  for (int k = 0; k < count; ++k) {
    Pedestrian ped = make_pedestrian();
    ped.truth = static_cast<int>(truth.size());
    TruthTrack track;
    track.type = AgentType::kPedestrian;
    track.length = rng.uniform(kMinLength, kMaxLength);
    track.width = std::min(track.length, rng.uniform(kMinLength, kMaxLength));
    track.height = rng.uniform(kMinHeight, kMaxHeight);
    truth.push_back(track);
    peds_.push_back(std::move(ped));
  }
}

PedestrianSim::Pedestrian PedestrianSim::make_pedestrian() {
  Pedestrian ped;
  const bool plain = net_.layout == Layout::kPlainRoad;
  int a = rng_.uniform_int(0, static_cast<int>(net_.arms.size()) - 1);
  int side = rng_.bernoulli(0.5) ? 1 : -1;
  const double s_junction = plain ? 0.0 : net_.walk_start;
  const double length = net_.arms[static_cast<size_t>(a)].length;
  double s = std::min(s_junction + std::min(rng_.exponential(kStartSpreadMean), kMaxStartDistance),
                      length - kEndMargin);
  ped.v_desired = rng_.uniform(kMinSpeed, kMaxSpeed);
  ped.lateral = rng_.uniform(-kMaxLateral, kMaxLateral);
  ped.sway_amplitude = rng_.uniform(kMinSway, kMaxSway);
  ped.sway_rate = rng_.uniform(kMinSwayRate, kMaxSwayRate);
  ped.sway_phase = rng_.uniform(0, kTwoPi);
  ped.standing = rng_.bernoulli(kStandingProbability);
  ped.heading = rng_.uniform(-kPi, kPi);

  PathBuilder path;
  auto walk = [&](double s_to) {
    const Arm& arm = net_.arms[static_cast<size_t>(a)];
    const double o = net_.sidewalk_offset(a, side);
    path.add(straight_points(arm, s, o, s_to, o));
    s = s_to;
  };
  auto cross = [&](int crosswalk) {
    const Crosswalk& cw = net_.crosswalks[static_cast<size_t>(crosswalk)];
    WaitPoint w;
    w.crosswalk = crosswalk;
    w.from = net_.sidewalk_offset(a, side);
    w.to = net_.sidewalk_offset(a, -side);
    w.s = path.length();
    path.add(straight_points(net_.arms[static_cast<size_t>(a)], cw.s, w.from, cw.s, w.to));
    w.s_end = path.length();
    ped.waits.push_back(w);
    side = -side;
  };
  if (ped.standing) {
    walk(s + kPointSpacing);
    ped.path = path.build();
    return ped;
  }
  bool inward = rng_.bernoulli(kInwardProbability);
  if (const int mid = net_.midblock_crosswalk[static_cast<size_t>(a)]; mid >= 0) {
    const double s_mid = net_.crosswalks[static_cast<size_t>(mid)].s;
    if ((inward ? s_mid < s : s_mid > s) && rng_.bernoulli(kMidblockCrossProbability)) {
      walk(s_mid);
      cross(mid);
      inward = rng_.bernoulli(0.5);
    }
  }
  if (inward) {
    walk(s_junction);
    for (int action = 0; action < 2; ++action) {
      const int cw = net_.junction_crosswalk[static_cast<size_t>(a)];
      if (cw >= 0 && rng_.bernoulli(kJunctionCrossProbability)) {
        cross(cw);
      } else if (side > 0) {  // round the corner onto the next arm's right sidewalk
        path.add(net_.corner_walks[static_cast<size_t>(a)].points());
        a = net_.next_ccw[static_cast<size_t>(a)];
        side = -1;
      } else {
        const int b = net_.prev_cw(a);
        path.add(net_.corner_walks[static_cast<size_t>(b)].reversed().points());
        a = b;
        side = 1;
      }
      s = s_junction;
      if (!rng_.bernoulli(kSecondActionProbability)) break;
    }
  }
  walk(net_.arms[static_cast<size_t>(a)].length);
  ped.path = path.build();
  ped.v = ped.v_desired;
  return ped;
}

bool PedestrianSim::may_cross(const Pedestrian& ped, const WaitPoint& w, double t,
                              const std::vector<uint8_t>& busy) const {
  if (busy[static_cast<size_t>(w.crosswalk)]) return false;
  const Crosswalk& cw = net_.crosswalks[static_cast<size_t>(w.crosswalk)];
  if (!cw.signalised) return true;
  // Walk while the crossed arm's traffic has red and the cross street's green lasts long enough.
  const int group = net_.arms[static_cast<size_t>(cw.arm)].signal_group;
  const double crossing_time = std::abs(w.to - w.from) / ped.v_desired;
  return net_.plan.light(group, t) == Light::kRed &&
         net_.plan.green_remaining(1 - group, t) > crossing_time * kWalkTimeShare;
}

void PedestrianSim::step(double t, const std::vector<uint8_t>& busy) {
  for (auto& list : users_) list.clear();
  for (Pedestrian& ped : peds_) {
    if (!ped.active || ped.standing) continue;
    double target = ped.v_desired;
    const WaitPoint* w = ped.next_wait < ped.waits.size() ? &ped.waits[ped.next_wait] : nullptr;
    if (w && !ped.cleared) {
      if (ped.s >= w->s - kDecisionDistance) ped.cleared = may_cross(ped, *w, t, busy);
      if (!ped.cleared) target = std::min(target, std::sqrt(2 * kAccel * std::max(w->s - ped.s, 0.0)));
    }
    ped.v = target > ped.v ? std::min(target, ped.v + kAccel * kDt) : std::max(target, ped.v - kAccel * kDt);
    ped.s += ped.v * kDt;
    if (w && !ped.cleared) ped.s = std::min(ped.s, w->s);
    if (w && ped.s > w->s_end) {
      ++ped.next_wait;
      ped.cleared = false;
      w = nullptr;
    }
    if (ped.v > kMovingSpeed) ped.heading = angle_of(ped.path.at(ped.s).t);
    if (ped.s >= ped.path.length()) ped.active = false;
    if (w && ped.s >= w->s) {
      const double f = (ped.s - w->s) / std::max(w->s_end - w->s, 1e-6);
      users_[static_cast<size_t>(w->crosswalk)].push_back({w->from + (w->to - w->from) * f, w->to > w->from ? 1.0 : -1.0});
    }
  }
}

void PedestrianSim::record(int step, double t, std::vector<TruthTrack>& truth) const {
  for (const Pedestrian& ped : peds_) {
    if (!ped.active) continue;
    const Pose2 pose = ped.path.at(ped.s);
    const Vec2 n = left_normal(pose.t);
    const double phase = ped.sway_rate * t + ped.sway_phase;
    const bool moving = ped.v > kMovingSpeed;
    const double sway = moving ? ped.sway_amplitude * std::sin(phase) : 0.0;
    const double sway_rate = moving ? ped.sway_amplitude * ped.sway_rate * std::cos(phase) : 0.0;
    const Vec2 vel = pose.t * ped.v + n * sway_rate;
    const double yaw = moving ? angle_of(vel) : ped.heading + kStandingWobble * std::sin(phase * 0.3);
    truth[static_cast<size_t>(ped.truth)].set(step, pose.p + n * (ped.lateral + sway), yaw, vel);
  }
}

}  // namespace trajrobust::synth
