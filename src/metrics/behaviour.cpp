// Ground-truth behaviour statistics of a dataset's targets (include/trajrobust/behaviour.h).
#include "trajrobust/behaviour.h"

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <tbb/parallel_for.h>

#include "trajrobust/lane_graph.h"
#include "trajrobust/shard.h"

namespace trajrobust {

using shard::Column;
using T = BehaviourThresholds;

Histogram::Histogram(float lo, float hi, float width)
    : lo_(lo), width_(width), bins_(static_cast<std::size_t>(std::lround((hi - lo) / width)) + 2, 0) {}

void Histogram::add(float v) {
  if (std::isnan(v)) return;
  const float u = (v - lo_) / width_;
  std::size_t b;
  if (u < 0) b = 0;
  else if (u >= static_cast<float>(bins_.size() - 2)) b = bins_.size() - 1;
  else b = static_cast<std::size_t>(u) + 1;
  ++bins_[b];
  ++n_;
}

void Histogram::merge(const Histogram& o) {
  for (std::size_t b = 0; b < bins_.size(); ++b) bins_[b] += o.bins_[b];
  n_ += o.n_;
}

double Histogram::quantile(double q) const {
  if (n_ == 0) return std::numeric_limits<double>::quiet_NaN();
  // The smallest bin whose cumulative count reaches ceil(q n) (at least 1).
  const auto rank = std::max<uint64_t>(1, static_cast<uint64_t>(std::ceil(q * static_cast<double>(n_))));
  uint64_t seen = 0;
  std::size_t b = 0;
  for (; b < bins_.size(); ++b) {
    seen += bins_[b];
    if (seen >= rank) break;
  }
  const std::size_t inner = bins_.size() - 2;
  if (b == 0) return lo_;
  if (b > inner) return lo_ + static_cast<double>(inner) * width_;
  return lo_ + (static_cast<double>(b) - 0.5) * width_;
}

void TypeBehaviour::merge(const TypeBehaviour& o) {
  targets += o.targets;
  for (std::size_t i = 0; i < trajectory_types.size(); ++i) trajectory_types[i] += o.trajectory_types[i];
  turning += o.turning;
  turning_late += o.turning_late;
  moving += o.moving;
  stopping += o.stopping;
  stopping_late += o.stopping_late;
  stopping_at_control += o.stopping_at_control;
  through_junction += o.through_junction;
  speed.merge(o.speed);
  accel.merge(o.accel);
  lane_offset.merge(o.lane_offset);
}

TypeBehaviour BehaviourSummary::all() const {
  TypeBehaviour a;
  for (const auto& t : by_type) a.merge(t);
  return a;
}

namespace {

bool is_stop_state(uint8_t s) {
  const auto st = static_cast<SignalState>(s);
  return st == SignalState::kStop || st == SignalState::kArrowStop || st == SignalState::kFlashingStop;
}

bool is_turn(uint8_t type) {
  using TT = TrajectoryType;
  const auto t = static_cast<TT>(type);
  return type != kUnclassified && (t == TT::kLeftTurn || t == TT::kRightTurn || t == TT::kLeftUTurn || t == TT::kRightUTurn);
}

// One scene's map, as the statistics read it (world frame).
struct SceneMap {
  LaneGraph lanes;
  std::vector<std::pair<float, float>> forks, stop_signs;
  std::vector<uint32_t> signals;  // signal rows
};

void load_map(const Shard& sh, const SceneView& v, SceneMap& m) {
  const auto px = sh.column<float>(shard::kPointX), py = sh.column<float>(shard::kPointY);
  const auto offsets = sh.column<uint32_t>(shard::kFeaturePointOffsets).subspan(v.feature_begin, v.num_features() + 1);
  const auto kind = sh.column<uint8_t>(shard::kFeatureKind).subspan(v.feature_begin, v.num_features());
  m.lanes.build(px, py, offsets, kind);
  m.forks.clear();
  for (int l = 0; l < m.lanes.num_lanes(); ++l)
    if (m.lanes.forks(l)) {
      const uint32_t last = m.lanes.point_end(l) - 1;
      m.forks.emplace_back(m.lanes.x(last), m.lanes.y(last));
    }
  m.stop_signs.clear();
  for (std::size_t f = 0; f < kind.size(); ++f)
    if (kind[f] == static_cast<uint8_t>(MapKind::kStopSign) && offsets[f + 1] > offsets[f])
      m.stop_signs.emplace_back(px[offsets[f]], py[offsets[f]]);
  m.signals.clear();
  for (uint32_t g = v.signal_begin; g < v.signal_end; ++g) m.signals.push_back(g);
}

float speed_at(const float* vx, const float* vy, int t) { return std::hypot(vx[t], vy[t]); }

// Within r of a stop sign, or of the stop point of a signal in a stop state at step t.
bool near_control(const Shard& sh, const SceneMap& m, float x, float y, int t) {
  constexpr float r2 = T::kControlRadius * T::kControlRadius;
  for (const auto& [sx, sy] : m.stop_signs)
    if ((sx - x) * (sx - x) + (sy - y) * (sy - y) <= r2) return true;
  const auto stop_x = sh.column<float>(shard::kSignalStopX), stop_y = sh.column<float>(shard::kSignalStopY);
  for (uint32_t g : m.signals) {
    if (!is_stop_state(sh.steps<uint8_t>(shard::kSignalState, g)[t])) continue;
    const float dx = stop_x[g] - x, dy = stop_y[g] - y;
    if (dx * dx + dy * dy <= r2) return true;
  }
  return false;
}

void measure_target(const Shard& sh, const SceneMap& m, uint32_t a, TypeBehaviour& out) {
  const float* x = sh.steps<float>(shard::kAgentX, a);
  const float* y = sh.steps<float>(shard::kAgentY, a);
  const float* h = sh.steps<float>(shard::kAgentHeading, a);
  const float* vx = sh.steps<float>(shard::kAgentVx, a);
  const float* vy = sh.steps<float>(shard::kAgentVy, a);
  const uint8_t* ok = sh.steps<uint8_t>(shard::kAgentValid, a);
  ++out.targets;
  const uint8_t type = classify_track(x, y, h, vx, vy, ok);
  ++out.trajectory_types[type == kUnclassified ? kTrajectoryTypeCount : type];

  // When the turn or the stop begins: the heading and speed over the history's last second.
  constexpr int c = kCurrentStep;
  int b = 0;
  while (b < c && !ok[b]) ++b;  // the earliest valid history step
  if (is_turn(type)) {
    ++out.turning;
    if (b < c && std::abs(wrap_angle(h[c] - h[b])) < T::kStraightHistory) ++out.turning_late;
  }

  // Stops: moving now, stopped later, and where.
  if (ok[c] && speed_at(vx, vy, c) >= T::kMovingSpeed) {
    ++out.moving;
    bool stopped = false, at_control = false;
    for (int t = c + 1; t < kSteps; ++t) {
      if (!ok[t] || speed_at(vx, vy, t) >= T::kStopSpeed) continue;
      stopped = true;
      if (near_control(sh, m, x[t], y[t], t)) {
        at_control = true;
        break;
      }
    }
    out.stopping += stopped;
    out.stopping_late += stopped && b < c && speed_at(vx, vy, b) - speed_at(vx, vy, c) < T::kSteadyHistory;
    out.stopping_at_control += at_control;
  }

  // Through a junction: near a fork in the future, well past it at the end.
  int last = kSteps - 1;
  while (last > c && !ok[last]) --last;
  if (ok[c] && last > c) {
    bool through = false;
    for (const auto& [fx, fy] : m.forks) {
      const float ex = x[last] - fx, ey = y[last] - fy;
      if (ex * ex + ey * ey < T::kJunctionBeyond * T::kJunctionBeyond) continue;
      for (int t = c; t <= last && !through; ++t) {
        const float dx = x[t] - fx, dy = y[t] - fy;
        through = ok[t] && dx * dx + dy * dy <= T::kJunctionRadius * T::kJunctionRadius;
      }
      if (through) break;
    }
    out.through_junction += through;
  }

  for (int t = 0; t < kSteps; ++t) {
    if (!ok[t]) continue;
    out.speed.add(speed_at(vx, vy, t));
    if (t >= T::kAccelHalfSpan && t + T::kAccelHalfSpan < kSteps && ok[t - T::kAccelHalfSpan] && ok[t + T::kAccelHalfSpan])
      out.accel.add((speed_at(vx, vy, t + T::kAccelHalfSpan) - speed_at(vx, vy, t - T::kAccelHalfSpan)) /
                    (2 * T::kAccelHalfSpan * kStepSeconds));
    if (t % T::kOffsetStride == 0 && m.lanes.num_lanes() > 0) out.lane_offset.add(m.lanes.nearest(x[t], y[t]).distance);
  }
}

BehaviourSummary summarize_shard(const std::string& path) {
  const auto sh = Shard::open(path, Verify::kFull);
  BehaviourSummary s;
  const auto type = sh->column<uint8_t>(shard::kAgentType);
  const auto predict = sh->column<uint8_t>(shard::kAgentPredict);
  SceneMap m;
  for (uint32_t i = 0; i < sh->num_scenes(); ++i) {
    const SceneView v = sh->scene(i);
    ++s.scenes;
    load_map(*sh, v, m);
    s.scenes_with_lanes += m.lanes.num_lanes() > 0;
    s.scenes_with_controls += !m.stop_signs.empty() || !m.signals.empty();
    for (uint32_t a = v.agent_begin; a < v.agent_end; ++a)
      if (predict[a]) measure_target(*sh, m, a, s.by_type[type[a]]);
  }
  return s;
}

double share(uint64_t part, uint64_t whole) {
  return whole ? static_cast<double>(part) / static_cast<double>(whole) : std::numeric_limits<double>::quiet_NaN();
}

nlohmann::ordered_json nan_null(double v) { return std::isnan(v) ? nlohmann::ordered_json() : nlohmann::ordered_json(v); }

constexpr std::array<double, 5> kQuantiles = {0.05, 0.25, 0.5, 0.75, 0.95};

nlohmann::ordered_json histogram_json(const Histogram& h) {
  nlohmann::ordered_json j;
  j["samples"] = h.count();
  for (double q : kQuantiles) {
    j["p" + std::to_string(static_cast<int>(std::lround(q * 100)))] = nan_null(h.quantile(q));
  }
  return j;
}

nlohmann::ordered_json type_json(const TypeBehaviour& t) {
  nlohmann::ordered_json j, buckets;
  j["targets"] = t.targets;
  for (int b = 0; b <= kTrajectoryTypeCount; ++b)
    buckets[std::string(trajectory_type_name(b == kTrajectoryTypeCount ? kUnclassified : static_cast<uint8_t>(b)))] =
        t.trajectory_types[static_cast<std::size_t>(b)];
  j["trajectory_types"] = buckets;
  j["turning"] = t.turning;
  j["turning_late"] = t.turning_late;
  j["turning_late_share"] = nan_null(share(t.turning_late, t.turning));
  j["moving"] = t.moving;
  j["stopping"] = t.stopping;
  j["stopping_share"] = nan_null(share(t.stopping, t.moving));
  j["stopping_late"] = t.stopping_late;
  j["stopping_late_share"] = nan_null(share(t.stopping_late, t.stopping));
  j["stopping_at_control"] = t.stopping_at_control;
  j["stopping_at_control_share"] = nan_null(share(t.stopping_at_control, t.moving));
  j["through_junction"] = t.through_junction;
  j["through_junction_share"] = nan_null(share(t.through_junction, t.targets));
  j["speed_mps"] = histogram_json(t.speed);
  j["accel_mps2"] = histogram_json(t.accel);
  j["lane_offset_m"] = histogram_json(t.lane_offset);
  return j;
}

}  // namespace

BehaviourSummary summarize_behaviour(const std::vector<std::string>& shard_paths) {
  std::vector<BehaviourSummary> parts(shard_paths.size());
  tbb::parallel_for(std::size_t{0}, shard_paths.size(), [&](std::size_t i) { parts[i] = summarize_shard(shard_paths[i]); });
  BehaviourSummary s;  // merged in shard order (integer sums: any order gives the same)
  for (const auto& p : parts) {
    s.scenes += p.scenes;
    s.scenes_with_lanes += p.scenes_with_lanes;
    s.scenes_with_controls += p.scenes_with_controls;
    for (int t = 0; t < kAgentTypeCount; ++t) s.by_type[static_cast<std::size_t>(t)].merge(p.by_type[static_cast<std::size_t>(t)]);
  }
  return s;
}

std::string BehaviourSummary::to_json() const {
  nlohmann::ordered_json j, types;
  j["scenes"] = scenes;
  j["scenes_with_lanes"] = scenes_with_lanes;
  j["scenes_with_controls"] = scenes_with_controls;
  j["all"] = type_json(all());
  for (int t = 0; t < kAgentTypeCount; ++t)
    if (by_type[static_cast<std::size_t>(t)].targets)
      types[std::string(agent_type_name(static_cast<AgentType>(t)))] = type_json(by_type[static_cast<std::size_t>(t)]);
  j["by_type"] = types;
  return j.dump(2) + "\n";
}

std::string BehaviourSummary::to_text() const {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  const auto pct = [](uint64_t part, uint64_t whole) {
    std::ostringstream o;
    o.setf(std::ios::fixed);
    o.precision(1);
    if (whole) o << 100.0 * share(part, whole) << "%";
    else o << "-";
    return o.str();
  };
  os << "scenes " << scenes << " (with lanes " << scenes_with_lanes << ", with stop signs or signals " << scenes_with_controls
     << ")\n";
  std::vector<std::pair<std::string, TypeBehaviour>> rows{{"all", all()}};
  for (int t = 0; t < kAgentTypeCount; ++t)
    if (by_type[static_cast<std::size_t>(t)].targets)
      rows.emplace_back(std::string(agent_type_name(static_cast<AgentType>(t))), by_type[static_cast<std::size_t>(t)]);
  for (const auto& [name, t] : rows) {
    os << "\n" << name << ": " << t.targets << " targets\n  trajectory types  ";
    for (int b = 0; b <= kTrajectoryTypeCount; ++b) {
      const uint64_t n = t.trajectory_types[static_cast<std::size_t>(b)];
      if (b == kTrajectoryTypeCount && n == 0) continue;
      os << (b ? ", " : "") << trajectory_type_name(b == kTrajectoryTypeCount ? kUnclassified : static_cast<uint8_t>(b)) << " "
         << pct(n, t.targets);
    }
    os << "\n  turning           " << pct(t.turning, t.targets) << " of targets; the turn begins after the current step for "
       << pct(t.turning_late, t.turning) << " of them\n"
       << "  moving now        " << pct(t.moving, t.targets) << " of targets; of those, " << pct(t.stopping, t.moving)
       << " stop within 8 s (braking begins after the current step for " << pct(t.stopping_late, t.stopping) << " of them), "
       << pct(t.stopping_at_control, t.moving) << " at a stop sign or a red signal\n"
       << "  through junction  " << pct(t.through_junction, t.targets) << " of targets\n";
    os.precision(2);
    const auto quantiles = [&](const char* label, const Histogram& h) {
      os << "  " << label;
      if (!h.count()) {
        os << "-\n";
        return;
      }
      for (double q : kQuantiles) os << " p" << std::lround(q * 100) << " " << h.quantile(q);
      os << " (" << h.count() << " samples)\n";
    };
    quantiles("speed m/s        ", t.speed);
    quantiles("accel m/s^2      ", t.accel);
    quantiles("lane offset m    ", t.lane_offset);
  }
  return os.str();
}

}  // namespace trajrobust
