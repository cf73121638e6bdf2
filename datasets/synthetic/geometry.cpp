#include "datasets/synthetic/geometry.h"

#include <algorithm>

namespace trajrobust::synth {

namespace {
constexpr double kMinSegment = 1e-6;       // closer points are merged
constexpr int kBezierSamples = 64;         // dense samples before resampling
constexpr double kMaxBezierTurn = 170.0 * kDegree;
constexpr double kStraightTurn = 1e-3;     // below this a connection is treated as straight
constexpr double kParallelEpsilon = 1e-12;
}  // namespace

Polyline::Polyline(const std::vector<Vec2>& points) {
  pts_.reserve(points.size());
  for (const Vec2& p : points)
    if (pts_.empty() || norm(p - pts_.back()) > kMinSegment) pts_.push_back(p);
  cum_.assign(pts_.size(), 0.0);
  for (size_t i = 1; i < pts_.size(); ++i) cum_[i] = cum_[i - 1] + norm(pts_[i] - pts_[i - 1]);
  tangents_.resize(pts_.size());
  for (size_t i = 0; i < pts_.size(); ++i) {
    const Vec2 before = i > 0 ? normalized(pts_[i] - pts_[i - 1]) : Vec2{0, 0};
    const Vec2 after = i + 1 < pts_.size() ? normalized(pts_[i + 1] - pts_[i]) : Vec2{0, 0};
    tangents_[i] = normalized(before + after);
  }
}

Pose2 Polyline::at(double s) const {
  const size_t n = pts_.size();
  if (n < 2) return {n ? pts_[0] : Vec2{}, Vec2{1, 0}};
  s = std::clamp(s, 0.0, cum_.back());
  size_t i = static_cast<size_t>(std::upper_bound(cum_.begin(), cum_.end(), s) - cum_.begin());
  i = std::clamp<size_t>(i, 1, n - 1) - 1;
  const double len = cum_[i + 1] - cum_[i];
  const double f = len > 0 ? (s - cum_[i]) / len : 0.0;
  return {pts_[i] + (pts_[i + 1] - pts_[i]) * f, normalized(tangents_[i] * (1.0 - f) + tangents_[i + 1] * f)};
}

std::vector<double> Polyline::curvatures() const {
  std::vector<double> k(pts_.size(), 0.0);
  for (size_t i = 1; i + 1 < pts_.size(); ++i) {
    const Vec2 a = pts_[i] - pts_[i - 1], b = pts_[i + 1] - pts_[i];
    const double turn = std::abs(std::atan2(cross(a, b), dot(a, b)));
    k[i] = turn / (0.5 * (norm(a) + norm(b)));
  }
  return k;
}

Polyline Polyline::reversed() const {
  std::vector<Vec2> r(pts_.rbegin(), pts_.rend());
  return Polyline(r);
}

Polyline resample(const std::vector<Vec2>& dense, double spacing) {
  const Polyline raw(dense);
  const double len = raw.length();
  const int n = std::max(1, static_cast<int>(std::ceil(len / spacing)));
  std::vector<Vec2> out;
  out.reserve(static_cast<size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) out.push_back(raw.at(len * k / n).p);
  return Polyline(out);
}

Polyline smooth_connection(Vec2 p0, Vec2 t0, Vec2 p1, Vec2 t1, double spacing) {
  const double chord = norm(p1 - p0);
  const double turn = std::min(std::abs(wrap_angle(angle_of(t1) - angle_of(t0))), kMaxBezierTurn);
  // Handle length of a Bezier approximating a circular arc of this turn.
  const double handle = turn < kStraightTurn
                            ? chord / 3.0
                            : chord * (4.0 / 3.0) * std::tan(turn / 4.0) / (2.0 * std::sin(turn / 2.0));
  const Vec2 c0 = p0 + t0 * handle, c1 = p1 - t1 * handle;
  std::vector<Vec2> dense;
  dense.reserve(kBezierSamples + 1);
  for (int k = 0; k <= kBezierSamples; ++k) {
    const double u = static_cast<double>(k) / kBezierSamples, w = 1.0 - u;
    dense.push_back(p0 * (w * w * w) + c0 * (3 * w * w * u) + c1 * (3 * w * u * u) + p1 * (u * u * u));
  }
  return resample(dense, spacing);
}

std::optional<std::pair<double, double>> segment_intersection(Vec2 a0, Vec2 a1, Vec2 b0, Vec2 b1) {
  const Vec2 da = a1 - a0, db = b1 - b0, d = b0 - a0;
  const double den = cross(da, db);
  if (std::abs(den) < kParallelEpsilon) return std::nullopt;
  const double ta = cross(d, db) / den, tb = cross(d, da) / den;
  if (ta < 0 || ta > 1 || tb < 0 || tb > 1) return std::nullopt;
  return std::make_pair(ta, tb);
}

std::optional<std::pair<double, double>> first_crossing(const Polyline& line, Vec2 a, Vec2 b) {
  const auto& p = line.points();
  const double min_x = std::min(a.x, b.x), max_x = std::max(a.x, b.x);
  const double min_y = std::min(a.y, b.y), max_y = std::max(a.y, b.y);
  for (size_t i = 0; i + 1 < p.size(); ++i) {
    // Cheap bounding-box rejection first: most segments are far away.
    if (std::max(p[i].x, p[i + 1].x) < min_x || std::min(p[i].x, p[i + 1].x) > max_x ||
        std::max(p[i].y, p[i + 1].y) < min_y || std::min(p[i].y, p[i + 1].y) > max_y)
      continue;
    if (const auto hit = segment_intersection(p[i], p[i + 1], a, b)) {
      const double s = line.s_at_vertex(i) + hit->first * (line.s_at_vertex(i + 1) - line.s_at_vertex(i));
      return std::make_pair(s, hit->second);
    }
  }
  return std::nullopt;
}

}  // namespace trajrobust::synth
