// Waymo's motion-prediction metric set (waymo_metrics.h; docs/metrics.md).
#include "trajrobust/waymo_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "trajrobust/batch.h"
#include "trajrobust/metrics.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kPi = std::numbers::pi_v<float>;

// The future-step index (0 = the step after the current one) of 2 Hz point p.
constexpr int future_index(int p) { return kWaymoStride * (p + 1) - 1; }

// Waymo's NormalizeAngle: into [-pi, pi).
float normalize_angle(float a) {
  const float r = std::fmod(a + kPi, 2 * kPi);
  return (r < 0 ? r + 2 * kPi : r) - kPi;
}

// mAP's bucket of a trajectory type: right U-turns are binned with right turns.
constexpr int map_bucket(int trajectory_type) {
  return trajectory_type == static_cast<int>(TrajectoryType::kRightUTurn) ? static_cast<int>(TrajectoryType::kRightTurn)
                                                                           : trajectory_type;
}

// An oriented box: centre, unit axis along the heading, half extents.
struct Box {
  float cx, cy, ux, uy, hl, hw;
};

// Whether two oriented boxes share an area greater than zero: the separating
// axis test on the four edge normals, strict, so boxes that only touch do not.
bool boxes_overlap(const Box& a, const Box& b) {
  const float dx = b.cx - a.cx, dy = b.cy - a.cy;
  auto separated = [&](float ax, float ay) {
    const float d = std::abs(dx * ax + dy * ay);
    const float ra = a.hl * std::abs(a.ux * ax + a.uy * ay) + a.hw * std::abs(-a.uy * ax + a.ux * ay);
    const float rb = b.hl * std::abs(b.ux * ax + b.uy * ay) + b.hw * std::abs(-b.uy * ax + b.ux * ay);
    return d >= ra + rb;
  };
  return !(separated(a.ux, a.uy) || separated(-a.uy, a.ux) || separated(b.ux, b.uy) || separated(-b.uy, b.ux));
}

// The unit direction from point a to point b; (1, 0), atan2(0, 0)'s angle, where they coincide.
std::pair<float, float> direction(const float* px, const float* py, int a, int b) {
  const float dx = px[b] - px[a], dy = py[b] - py[a];
  const float n = std::sqrt(dx * dx + dy * dy);
  if (!(n > 0)) return {1.f, 0.f};
  return {dx / n, dy / n};
}

// The box of predicted point p, with the heading of the 2 Hz polyline there:
// forward at the first point, backward at the last, otherwise the circular mean
// of the two neighbouring directions (Waymo's newer AverageAngle, atan2 of the
// summed sines and cosines, which is the direction of the summed unit vectors).
Box predicted_box(const float* px, const float* py, int p, float length, float width) {
  std::pair<float, float> u;
  if (p == 0) {
    u = direction(px, py, 0, 1);
  } else if (p == kWaymoPoints - 1) {
    u = direction(px, py, p - 1, p);
  } else {
    const auto a = direction(px, py, p, p + 1), b = direction(px, py, p - 1, p);
    const float sx = a.first + b.first, sy = a.second + b.second;
    const float n = std::sqrt(sx * sx + sy * sy);
    u = n > 0 ? std::pair{sx / n, sy / n} : std::pair{1.f, 0.f};
  }
  return {px[p], py[p], u.first, u.second, 0.5f * length, 0.5f * width};
}

// The other agents an object's boxes can meet: those valid at the current step,
// each with the bounding box of its 2 Hz ground-truth centres, grown by its
// bounding circle. Built once per scene and shared by the scene's targets, so an
// object tests the agents near its path only.
struct SceneAgents {
  const Shard* shard = nullptr;
  uint32_t scene = 0;
  std::vector<uint32_t> agent;
  std::vector<float> radius, lox, loy, hix, hiy;

  void build(const SceneView& view) {
    shard = view.shard;
    scene = view.index;
    agent.clear(), radius.clear(), lox.clear(), loy.clear(), hix.clear(), hiy.clear();
    const Shard& sh = *view.shard;
    const float* lengths = sh.column<float>(shard::kAgentLength).data();
    const float* widths = sh.column<float>(shard::kAgentWidth).data();
    const float* xs = sh.column<float>(shard::kAgentX).data();
    const float* ys = sh.column<float>(shard::kAgentY).data();
    const uint8_t* valids = sh.column<uint8_t>(shard::kAgentValid).data();
    constexpr float kInf = std::numeric_limits<float>::infinity();
    for (uint32_t a = view.agent_begin; a < view.agent_end; ++a) {
      const std::size_t row = static_cast<std::size_t>(a) * kSteps;
      if (!valids[row + kCurrentStep]) continue;
      const float r = 0.5f * std::sqrt(lengths[a] * lengths[a] + widths[a] * widths[a]);
      float x0 = kInf, y0 = kInf, x1 = -kInf, y1 = -kInf;
      for (int p = 0; p < kWaymoPoints; ++p) {
        const std::size_t i = row + static_cast<std::size_t>(kHistorySteps + future_index(p));
        if (!valids[i]) continue;
        x0 = std::min(x0, xs[i]), x1 = std::max(x1, xs[i]);
        y0 = std::min(y0, ys[i]), y1 = std::max(y1, ys[i]);
      }
      agent.push_back(a);
      radius.push_back(r);
      lox.push_back(x0 - r), loy.push_back(y0 - r), hix.push_back(x1 + r), hiy.push_back(y1 + r);
    }
  }
};

// The first 2 Hz point at which the object's box, moved along (px, py), overlaps
// another agent's ground-truth box; every agent valid at the current step and at
// that point's step counts, as in Waymo's ComputeOverlapRate. Bounding boxes and
// circles rule out most pairs; the oriented boxes are built for the rest only.
uint8_t first_overlap(const AgentBatch& batch, int slot, const SceneAgents& others, const float* px, const float* py) {
  const Shard& sh = *others.shard;
  const uint32_t self = batch.refs[static_cast<std::size_t>(slot)].agent;
  const float length = batch.length[static_cast<std::size_t>(slot)], width = batch.width[static_cast<std::size_t>(slot)];
  const float self_radius = 0.5f * std::sqrt(length * length + width * width);
  float x0 = px[0], y0 = py[0], x1 = px[0], y1 = py[0];
  for (int p = 1; p < kWaymoPoints; ++p) x0 = std::min(x0, px[p]), x1 = std::max(x1, px[p]), y0 = std::min(y0, py[p]), y1 = std::max(y1, py[p]);
  x0 -= self_radius, y0 -= self_radius, x1 += self_radius, y1 += self_radius;
  const float* lengths = sh.column<float>(shard::kAgentLength).data();
  const float* widths = sh.column<float>(shard::kAgentWidth).data();
  const float* xs = sh.column<float>(shard::kAgentX).data();
  const float* ys = sh.column<float>(shard::kAgentY).data();
  const float* headings = sh.column<float>(shard::kAgentHeading).data();
  const uint8_t* valids = sh.column<uint8_t>(shard::kAgentValid).data();
  int first = kWaymoPoints;
  for (std::size_t j = 0; j < others.agent.size(); ++j) {
    // Apart by bounding boxes (touching ones are tested in full: an overlap needs a positive area).
    if (others.hix[j] < x0 || others.lox[j] > x1 || others.hiy[j] < y0 || others.loy[j] > y1) continue;
    const uint32_t a = others.agent[j];
    if (a == self) continue;
    const std::size_t row = static_cast<std::size_t>(a) * kSteps;
    const float reach = self_radius + others.radius[j];
    for (int p = 0; p < first; ++p) {
      const std::size_t i = row + static_cast<std::size_t>(kHistorySteps + future_index(p));
      const float dx = xs[i] - px[p], dy = ys[i] - py[p];
      if (!valids[i] || dx * dx + dy * dy >= reach * reach) continue;  // bounding circles apart: no overlap
      const Box other{xs[i], ys[i], std::cos(headings[i]), std::sin(headings[i]), 0.5f * lengths[a], 0.5f * widths[a]};
      if (boxes_overlap(predicted_box(px, py, p, length, width), other)) {
        first = p;
        break;
      }
    }
  }
  return first == kWaymoPoints ? WaymoObjectMetrics::kNoOverlap : static_cast<uint8_t>(first);
}

}  // namespace

std::string_view trajectory_type_name(uint8_t type) {
  static constexpr std::string_view kNames[kTrajectoryTypeCount] = {
      "stationary", "straight", "straight_left", "straight_right", "left_u_turn", "left_turn", "right_u_turn", "right_turn"};
  return type < kTrajectoryTypeCount ? kNames[type] : "unclassified";
}

uint8_t classify_track(const float* x, const float* y, const float* heading, const float* vx, const float* vy,
                       const uint8_t* valid) {
  constexpr int s = kCurrentStep;
  if (!valid[s]) return kUnclassified;
  int e = kSteps - 1;
  while (e > s && !valid[e]) --e;
  if (e == s) return kUnclassified;
  const float ddx = x[e] - x[s], ddy = y[e] - y[s];
  const float displacement = std::hypot(ddx, ddy);
  const float c = std::cos(heading[s]), sn = std::sin(heading[s]);
  const float lon = ddx * c + ddy * sn, lat = -ddx * sn + ddy * c;
  const float heading_diff = normalize_angle(heading[e] - heading[s]);
  const float max_speed = std::max(std::hypot(vx[s], vy[s]), std::hypot(vx[e], vy[e]));
  using T = TrajectoryType;
  T t;
  if (max_speed < kStationarySpeed && displacement < kStationaryDisplacement) {
    t = T::kStationary;
  } else if (std::abs(heading_diff) < kStraightHeading) {
    t = std::abs(lat) < kStraightLateral ? T::kStraight : lat < 0 ? T::kStraightRight : T::kStraightLeft;
  } else if (lat < 0) {
    t = lon < kUTurnLongitudinal ? T::kRightUTurn : T::kRightTurn;
  } else {
    t = lon < kUTurnLongitudinal ? T::kLeftUTurn : T::kLeftTurn;
  }
  return static_cast<uint8_t>(t);
}

uint8_t classify_track(const AgentBatch& b, int slot) {
  const std::size_t o = b.at(slot, 0);
  return classify_track(&b.x[o], &b.y[o], &b.heading[o], &b.vx[o], &b.vy[o], &b.valid[o]);
}

void compute_waymo_metrics(const AgentBatch& batch, const Prediction& pred, const uint8_t* entries, TrajectoryMetrics* out) {
  alignas(64) float px[kMaxModes][kWaymoPoints], py[kMaxModes][kWaymoPoints];
  SceneAgents others;  // of the last slot's scene: a batch holds each scene's targets side by side
  for (int s = 0; s < batch.size(); ++s) {
    TrajectoryMetrics& m = out[s];
    WaymoObjectMetrics w;
    w.ade.fill(kNaN);
    if (!m.scored) {
      m.waymo = w;
      continue;
    }
    const int n = std::min(entries ? static_cast<int>(entries[s]) : pred.modes, std::min(pred.modes, kMaxModes));
    w.entries = static_cast<uint8_t>(n);
    const std::size_t g = batch.at(s, kHistorySteps);
    // The miss thresholds' speed scale, as compute_metrics takes it (so hits agree with `miss`).
    const std::size_t c = batch.at(s, kCurrentStep);
    const float speed = batch.valid[c] ? std::hypot(batch.vx[c], batch.vy[c]) : 0.f;
    const float scale = miss_threshold_scale(speed);
    int best = 0;
    for (int k = 0; k < n; ++k) {
      w.confidence[static_cast<std::size_t>(k)] = pred.prob[static_cast<std::size_t>(s) * pred.modes + k];
      if (w.confidence[static_cast<std::size_t>(k)] > w.confidence[static_cast<std::size_t>(best)]) best = k;
      const std::size_t o = pred.at(s, k);
      float sum = 0;
      int valid = 0;
      std::size_t h = 0;
      for (int p = 0; p < kWaymoPoints; ++p) {
        const int t = future_index(p);
        px[k][p] = pred.x[o + static_cast<std::size_t>(t)];
        py[k][p] = pred.y[o + static_cast<std::size_t>(t)];
        const std::size_t gt = g + static_cast<std::size_t>(t);
        if (batch.valid[gt]) {
          const float dx = px[k][p] - batch.x[gt], dy = py[k][p] - batch.y[gt];
          sum += std::sqrt(dx * dx + dy * dy);
          ++valid;
        }
        if (h < kWaymoHorizonPoint.size() && p == kWaymoHorizonPoint[h]) {
          if (valid) w.ade[h] = std::isnan(w.ade[h]) ? sum / valid : std::min(w.ade[h], sum / static_cast<float>(valid));
          if (batch.valid[gt]) {
            const float dx = px[k][p] - batch.x[gt], dy = py[k][p] - batch.y[gt];
            const float ch = std::cos(batch.heading[gt]), sh = std::sin(batch.heading[gt]);
            const float lon = dx * ch + dy * sh, lat = -dx * sh + dy * ch;
            if (std::abs(lon) <= kHorizons[h].longitudinal * scale && std::abs(lat) <= kHorizons[h].lateral * scale)
              w.hits[h] |= static_cast<uint8_t>(1u << k);
          }
          ++h;
        }
      }
    }
    if (n > 0) {
      const SceneView scene = batch.scene(s);
      if (others.shard != scene.shard || others.scene != scene.index) others.build(scene);
      w.first_overlap = first_overlap(batch, s, others, px[best], py[best]);
    }
    m.waymo = w;
  }
}

void ExactMean::add(double v) {
  // Fixed point at 2^-32: exact sums in any order. Values beyond 2^60 are clamped
  // (no metric of a sane prediction comes near).
  constexpr double kLimit = 0x1p60;
  v = std::clamp(v, -kLimit, kLimit);
  const double hi = std::trunc(v), lo = v - hi;
  sum_ += static_cast<ExactSum>(static_cast<int64_t>(hi)) * (static_cast<ExactSum>(1) << 32) +
          static_cast<ExactSum>(std::llround(std::ldexp(lo, 32)));
  ++n_;
}

double ExactMean::mean() const {
  if (n_ == 0) return std::nan("");
  const ExactSum whole = sum_ >> 32;
  const double frac = std::ldexp(static_cast<double>(sum_ - (whole << 32)), -32);
  return (static_cast<double>(whole) + frac) / static_cast<double>(n_);
}

double average_precision(std::vector<std::pair<float, bool>> samples, uint64_t objects) {
  if (samples.empty() || objects == 0) return 0;
  // Confidence descending; among equal confidences false positives first (Waymo's SortSamples).
  std::sort(samples.begin(), samples.end(), [](const auto& a, const auto& b) {
    if (a.first != b.first) return a.first > b.first;
    return !a.second && b.second;
  });
  std::vector<double> precision(samples.size()), recall(samples.size());
  uint64_t tp = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    tp += samples[i].second;
    precision[i] = static_cast<double>(tp) / static_cast<double>(i + 1);
    recall[i] = static_cast<double>(tp) / static_cast<double>(objects);
  }
  // Sum over recall steps of the best precision at that recall or beyond.
  double ap = 0, best = 0, prev_recall = 0;
  std::vector<double> envelope(samples.size());
  for (std::size_t i = samples.size(); i-- > 0;) envelope[i] = best = std::max(best, precision[i]);
  for (std::size_t i = 0; i < samples.size(); ++i) {
    ap += (recall[i] - prev_recall) * envelope[i];
    prev_recall = recall[i];
  }
  return ap;
}

void WaymoAccumulator::add(uint8_t object_type, uint8_t trajectory_type, const TrajectoryMetrics& m) {
  if (!m.scored || m.waymo.entries == 0) return;
  const WaymoObjectMetrics& w = m.waymo;
  const int tt = trajectory_type < kTrajectoryTypeCount ? trajectory_type : kTrajectoryTypeCount;
  auto& by_h = cells_[object_type < kAgentTypeCount ? object_type : 0][static_cast<std::size_t>(tt)];
  // Entries by confidence, descending (equal confidences give the same samples in any order).
  std::array<int, kMaxModes> order{};
  for (int k = 0; k < w.entries; ++k) order[static_cast<std::size_t>(k)] = k;
  std::stable_sort(order.begin(), order.begin() + w.entries,
                   [&](int a, int b) { return w.confidence[static_cast<std::size_t>(a)] > w.confidence[static_cast<std::size_t>(b)]; });
  for (std::size_t h = 0; h < 3; ++h) {
    Cell& c = by_h[h];
    if (!std::isnan(w.ade[h])) c.ade.add(w.ade[h]);
    c.overlap.add(w.first_overlap <= kWaymoHorizonPoint[h] ? 1.0 : 0.0);
    if (m.miss[h] < 0) continue;  // ground truth invalid at the horizon: no FDE, miss or precision sample
    c.fde.add(m.min_fde[h]);
    c.miss.add(m.miss[h]);
    if (tt == kTrajectoryTypeCount) continue;  // unclassified objects add nothing to mAP
    bool found = false;
    for (int i = 0; i < w.entries; ++i) {
      const int k = order[static_cast<std::size_t>(i)];
      const bool hit = (w.hits[h] >> k) & 1u;
      const float conf = w.confidence[static_cast<std::size_t>(k)];
      c.samples.emplace_back(conf, hit && !found);  // mAP: a later hit is a false positive
      if (!hit || !found) c.soft_samples.emplace_back(conf, hit && !found);  // soft mAP: it is ignored
      found = found || hit;
    }
    ++c.objects;
  }
}

void WaymoAccumulator::Cell::merge_means(const Cell& o) {
  ade.merge(o.ade);
  fde.merge(o.fde);
  miss.merge(o.miss);
  overlap.merge(o.overlap);
}

namespace {

// Samples and objects of one mAP bucket, gathered from several cells.
struct ApInput {
  std::vector<std::pair<float, bool>> samples, soft;
  uint64_t objects = 0;
  template <class C>
  void add(const C& c) {
    samples.insert(samples.end(), c.samples.begin(), c.samples.end());
    soft.insert(soft.end(), c.soft_samples.begin(), c.soft_samples.end());
    objects += c.objects;
  }
};

template <class C>
WaymoBundle means(const C& c) {
  WaymoBundle b;
  b.objects = c.ade.count();
  b.min_ade = c.ade.mean();
  b.min_fde = c.fde.mean();
  b.miss_rate = c.miss.mean();
  b.overlap_rate = c.overlap.mean();
  return b;
}

}  // namespace

std::array<WaymoBundle, 3> WaymoAccumulator::by_object_type(AgentType type) const {
  std::array<WaymoBundle, 3> out;
  const auto& by_tt = cells_[static_cast<std::size_t>(type)];
  for (std::size_t h = 0; h < 3; ++h) {
    Cell merged;
    std::array<ApInput, kTrajectoryTypeCount> ap;
    for (std::size_t tt = 0; tt <= kTrajectoryTypeCount; ++tt) {
      const Cell& c = by_tt[tt][h];
      merged.merge_means(c);
      // mAP's buckets fold right U-turns into right turns, as Waymo's code does.
      if (tt < kTrajectoryTypeCount) ap[static_cast<std::size_t>(map_bucket(static_cast<int>(tt)))].add(c);
    }
    WaymoBundle b = means(merged);
    double sum = 0, soft_sum = 0;
    int buckets = 0;
    for (const ApInput& a : ap) {
      if (a.samples.empty()) continue;  // an empty bucket is left out of the mean
      sum += average_precision(a.samples, a.objects);
      soft_sum += average_precision(a.soft, a.objects);
      ++buckets;
    }
    b.map = b.objects ? (buckets ? sum / buckets : 0.0) : std::nan("");
    b.soft_map = b.objects ? (buckets ? soft_sum / buckets : 0.0) : std::nan("");
    out[h] = b;
  }
  return out;
}

std::array<WaymoBundle, 3> WaymoAccumulator::by_trajectory_type(uint8_t trajectory_type) const {
  std::array<WaymoBundle, 3> out;
  const std::size_t tt = trajectory_type < kTrajectoryTypeCount ? trajectory_type : kTrajectoryTypeCount;
  for (std::size_t h = 0; h < 3; ++h) {
    Cell merged;
    ApInput a;
    for (const auto& by_tt : cells_) {
      const Cell& c = by_tt[tt][h];
      merged.merge_means(c);
      a.add(c);
    }
    WaymoBundle b = means(merged);
    const bool ap = b.objects && tt < kTrajectoryTypeCount;
    b.map = ap ? average_precision(a.samples, a.objects) : std::nan("");
    b.soft_map = ap ? average_precision(a.soft, a.objects) : std::nan("");
    out[h] = b;
  }
  return out;
}

}  // namespace trajrobust
