// What the road index's files share (road_index.cpp builds it; the two
// rasterisers and the segment query read it): the Embree device, the scene
// handle, and the geometry of a drawn road line.
#pragma once

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>

#include "trajrobust/rasterizer.h"

namespace trajrobust {

// The process's one Embree device (embree_device.cpp); never released, so
// thread-local caches may release their scenes in any order at exit.
RTCDevice embree_device();
// The device's last error in words ("out of memory").
std::string embree_error(RTCDevice device);

struct RoadScene::Impl {
  RTCScene scene = nullptr;  // null when the scene has no segment
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
  }
};

namespace road {

// The intersection filter of the index's quads (road_draw_rays.cpp): it turns
// every quad a ray of draw_rays passes through into coverage. The tiles and
// the segment query never shoot rays, so only draw_rays calls it.
void ray_coverage_filter(const RTCFilterFunctionNArguments* args);

constexpr float kMpp = raster::kMetresPerPixel;
constexpr float kHalfWidthPx = 0.5f * raster::kRoadLineWidthPixels;
// Coverage is zero beyond kHalfWidthPx + 0.5 pixels from the segment; the quads
// reach a little further so a ray grazing a quad's border only ever sees zero.
constexpr float kReachM = (kHalfWidthPx + 0.5f + 1.f / 64.f) * kMpp;

inline float segment_distance2(float qx, float qy, const RoadScene::Segment& s) {
  const float ax = qx - s.x0, ay = qy - s.y0, dx = s.x1 - s.x0, dy = s.y1 - s.y0;
  const float len2 = dx * dx + dy * dy;
  const float u = len2 > 0.f ? std::clamp((ax * dx + ay * dy) / len2, 0.f, 1.f) : 0.f;
  const float ex = ax - u * dx, ey = ay - u * dy;
  return ex * ex + ey * ey;
}

// The raster rows [row0, row1) a segment whose rows span [lo, hi] can light:
// coverage is zero at the reach (kHalfWidthPx + 0.5) and beyond, so only rows
// strictly within it of the span, with a margin of 1/64 px, far above the
// rounding of the span and of the tile coordinates the kernel sees
// (RoadIndex.SegmentRowsHoldEveryLitRow). A tile's rows are these less its
// first row, clipped to the tile (integers only: draw works them out per tile).
inline std::pair<int, int> segment_rows(float lo, float hi) {
  constexpr float kRowReach = kHalfWidthPx + 0.5f + 1.f / 64.f;
  return {kernels::floor_int(lo - kRowReach) + 1, kernels::ceil_int(hi + kRowReach)};
}

inline float road_coverage(float distance_m) { return kernels::edge_coverage(distance_m / kMpp - kHalfWidthPx); }

// Consecutive segments of a polyline are drawn as one while every point in
// between is within this of the chord (0.02 px: invisible, far fewer quads).
constexpr float kMergeToleranceM = 0.02f * kMpp;

// Whether every point strictly between a and b lies within kMergeToleranceM of chord a-b:
// across = |e x d| / len <= tolerance and along = (e . d) / len within [0, len].
// A point whose products are inside by a margin (1e-9, far above double
// rounding) is inside whatever the divisions round to, so only points near the
// edge pay for them: the same chords as dividing for every point
// (RoadIndex.ChordMergingDividesOnlyNearTheEdgeWithTheSameAnswers), without the
// two divisions a point that made the index's build a quarter of the raster's time.
inline bool within_chord(const float* gx, const float* gy, uint32_t a, uint32_t b) {
  const double dx = gx[b] - gx[a], dy = gy[b] - gy[a], len = std::sqrt(dx * dx + dy * dy);
  if (len <= 0) return false;
  constexpr double kInside = 1 - 1e-9, kTolerance = kMergeToleranceM;
  const double across_in = kTolerance * len * kInside, along_in = len * len * kInside;
  for (uint32_t p = a + 1; p < b; ++p) {
    const double ex = gx[p] - gx[a], ey = gy[p] - gy[a];
    const double dot = ex * dx + ey * dy, cross = std::fabs(ex * dy - ey * dx);
    if (cross < across_in && dot >= 0 && dot < along_in) continue;
    const double along = dot / len, across = cross / len;
    if (across > kTolerance || along < 0 || along > len) return false;
  }
  return true;
}

// A certificate that spares within_chord its pass over the points for most
// chords: the greedy merge asks within_chord(a, b) for b = a + 2, a + 3, ...,
// each pass reading every point in between, so a long straight polyline cost
// the square of its length. The sleeve keeps, point by point, the directions
// from a that pass within the tolerance of every interior point (an interval
// of angles) and the farthest interior point; a chord whose direction is
// inside that interval and whose length passes that point, both by a margin
// far above double rounding, is certainly within. It never says yes where
// within_chord says no (RoadIndex.ChordSleeveNeverCertifiesAChordWithinChordRejects);
// anything uncertain goes to within_chord, so the segments are the same.
class ChordSleeve {
 public:
  ChordSleeve(const float* gx, const float* gy, uint32_t a) : gx_(gx), gy_(gy), a_(a) {}
  // Point p joins the interior of the chords asked about next.
  void add(uint32_t p) {
    const double ex = gx_[p] - gx_[a_], ey = gy_[p] - gy_[a_];  // as within_chord forms them
    const double r2 = ex * ex + ey * ey, r = std::sqrt(r2);
    if (!(r > kNear)) {  // near a (or not finite): any direction passes across, but not always along
      blind_ = true;
      return;
    }
    max_r_ = std::max(max_r_, r);
    if (!has_ref_) {
      ux_ = ex / r;
      uy_ = ey / r;
      has_ref_ = true;
    }
    double t;
    if (!slope(ex, ey, t)) {  // far from the first point's direction: leave it to within_chord
      blind_ = true;
      return;
    }
    // The directions within the tolerance of p: its angle phi +- alpha with
    // sin(alpha) = tolerance / r (alpha <= 30 degrees), as tangents: |phi| <
    // 0.9 keeps phi +- alpha inside (-pi/2, pi/2), where the tangent rises.
    const double ta = kTolerance / std::sqrt(r2 - kTolerance * kTolerance);
    lo_ = std::max(lo_, (t - ta) / (1 + t * ta));
    hi_ = std::min(hi_, (t + ta) / (1 - t * ta));
  }
  // True only if within_chord(gx, gy, a, b) is true, b's interior being the points added.
  bool certainly_within(uint32_t b) const {
    if (blind_ || !has_ref_) return false;
    const double dx = gx_[b] - gx_[a_], dy = gy_[b] - gy_[a_];
    const double len = std::sqrt(dx * dx + dy * dy);
    if (!(len > max_r_ * (1 + kMargin) + kMargin)) return false;  // along <= len for every point
    const auto [c, d] = in_ref_frame(dx, dy);
    if (!(d > 0)) return false;
    // Inside the interval by kMargin radians: a tangent gap g spans at least
    // g / (1 + t^2) radians for the larger t of its ends. Then each point's
    // angle to the chord is at most its alpha less kMargin: across <=
    // tolerance - r * kMargin * cos(30 deg), and along > 0.
    const double t = c / d;
    return t - lo_ > kMargin * (1 + std::max(t * t, lo_ * lo_)) && hi_ - t > kMargin * (1 + std::max(t * t, hi_ * hi_));
  }

 private:
  static constexpr double kTolerance = kMergeToleranceM, kNear = 2 * kTolerance, kMargin = 1e-7, kMaxSlope = 1.2601582;  // tan(0.9)
  // (across, along): e's cross and dot products with the first point's direction.
  std::pair<double, double> in_ref_frame(double ex, double ey) const { return {ux_ * ey - uy_ * ex, ux_ * ex + uy_ * ey}; }
  // The tangent of e's angle to the first point's direction, if that angle is within 0.9 rad.
  bool slope(double ex, double ey, double& t) const {
    const auto [c, d] = in_ref_frame(ex, ey);
    if (!(d > 0) || !(std::fabs(c) < kMaxSlope * d)) return false;
    t = c / d;
    return true;
  }
  const float* gx_;
  const float* gy_;
  uint32_t a_;
  double ux_ = 1, uy_ = 0, lo_ = -1e300, hi_ = 1e300, max_r_ = 0;
  bool has_ref_ = false, blind_ = false;
};

}  // namespace road
}  // namespace trajrobust
