// Plane geometry for the road network and the simulation: 2-D vectors,
// arc-length parameterised polylines and smooth connecting curves.
#pragma once

#include <cmath>
#include <numbers>
#include <optional>
#include <utility>
#include <vector>

namespace trajrobust::synth {

inline constexpr double kPi = std::numbers::pi;
inline constexpr double kTwoPi = 2.0 * std::numbers::pi;
inline constexpr double kDegree = kPi / 180.0;

struct Vec2 {
  double x = 0, y = 0;
};
inline Vec2 operator+(Vec2 a, Vec2 b) { return {a.x + b.x, a.y + b.y}; }
inline Vec2 operator-(Vec2 a, Vec2 b) { return {a.x - b.x, a.y - b.y}; }
inline Vec2 operator-(Vec2 a) { return {-a.x, -a.y}; }
inline Vec2 operator*(Vec2 a, double k) { return {a.x * k, a.y * k}; }
inline double dot(Vec2 a, Vec2 b) { return a.x * b.x + a.y * b.y; }
inline double cross(Vec2 a, Vec2 b) { return a.x * b.y - a.y * b.x; }
inline double norm(Vec2 a) { return std::sqrt(a.x * a.x + a.y * a.y); }
inline Vec2 unit(double angle) { return {std::cos(angle), std::sin(angle)}; }
inline Vec2 left_normal(Vec2 t) { return {-t.y, t.x}; }
inline double angle_of(Vec2 v) { return std::atan2(v.y, v.x); }
inline double wrap_angle(double a) { return std::remainder(a, kTwoPi); }
inline Vec2 normalized(Vec2 v) {
  const double n = norm(v);
  return n > 0 ? v * (1.0 / n) : Vec2{1, 0};
}

// Position and unit tangent on a curve.
struct Pose2 {
  Vec2 p;
  Vec2 t{1, 0};
};

// A polyline with cumulative arc length. Tangents are blended between
// vertices so that headings read off it change smoothly, not per segment.
class Polyline {
 public:
  Polyline() = default;
  explicit Polyline(const std::vector<Vec2>& points);

  const std::vector<Vec2>& points() const { return pts_; }
  double length() const { return cum_.empty() ? 0.0 : cum_.back(); }
  double s_at_vertex(size_t i) const { return cum_[i]; }
  Pose2 at(double s) const;  // s is clamped to [0, length]
  std::vector<double> curvatures() const;  // per vertex, 1/m, unsigned; 0 at the ends
  Polyline reversed() const;

 private:
  std::vector<Vec2> pts_, tangents_;
  std::vector<double> cum_;
};

// Resamples a point sequence at uniform arc-length spacing (at most `spacing`).
Polyline resample(const std::vector<Vec2>& dense, double spacing);

// Cubic Bezier from p0 leaving along t0 to p1 arriving along t1 (unit
// tangents); handles are sized so that a turn approximates a circular arc.
Polyline smooth_connection(Vec2 p0, Vec2 t0, Vec2 p1, Vec2 t1, double spacing);

// Where segment a0-a1 crosses b0-b1: fractions along each, if they cross.
std::optional<std::pair<double, double>> segment_intersection(Vec2 a0, Vec2 a1, Vec2 b0, Vec2 b1);

// First crossing of `line` with segment a-b: arc length on the line and fraction along a-b.
std::optional<std::pair<double, double>> first_crossing(const Polyline& line, Vec2 a, Vec2 b);

}  // namespace trajrobust::synth
