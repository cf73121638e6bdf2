// The OpenCV rasteriser: the reference the Embree one is measured against.
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "trajrobust/rasterizer.h"

namespace trajrobust {

namespace {

// Sub-pixel coordinates for OpenCV: 4 fractional bits.
constexpr int kShiftBits = 4;
constexpr float kShiftScale = 1 << kShiftBits;

// Points further out than this (pixels) are skipped, as NaNs are: OpenCV's
// fixed-point coordinates would overflow.
constexpr float kFarPixels = 1e5f;

bool drawable(float x, float y) {
  return std::isfinite(x) && std::isfinite(y) && std::fabs(raster::to_col(x)) < kFarPixels && std::fabs(raster::to_row(y)) < kFarPixels;
}

cv::Point to_point(float x, float y) {
  // OpenCV's pixel centres are at integer coordinates; raster.h's mapping gives centre coordinates.
  return {static_cast<int>(std::lround(raster::to_col(x) * kShiftScale)),
          static_cast<int>(std::lround(raster::to_row(y) * kShiftScale))};
}

void draw_box(cv::Mat& img, float cx, float cy, float heading, float length, float width, int line_type) {
  if (!drawable(cx, cy) || !std::isfinite(heading) || !(length < kFarPixels) || !(width < kFarPixels)) return;
  const float c = std::cos(heading), s = std::sin(heading);
  // cv::fillConvexPoly also fills the pixels its edges pass through, half a
  // pixel beyond the polygon: shrink by that much so the filled pixels are
  // those whose centres lie inside the box (what edge_coverage >= 0.5 gives).
  const float shrink = 0.5f * raster::kMetresPerPixel;
  const float hl = std::max(0.5f * std::max(length, raster::kMetresPerPixel) - shrink, 0.f);
  const float hw = std::max(0.5f * std::max(width, raster::kMetresPerPixel) - shrink, 0.f);
  const cv::Point pts[4] = {to_point(cx + c * hl - s * hw, cy + s * hl + c * hw), to_point(cx + c * hl + s * hw, cy + s * hl - c * hw),
                            to_point(cx - c * hl + s * hw, cy - s * hl - c * hw), to_point(cx - c * hl - s * hw, cy - s * hl + c * hw)};
  cv::fillConvexPoly(img, pts, 4, cv::Scalar(255), line_type, kShiftBits);
}

}  // namespace

void rasterize_opencv(const ModelInput& in, int slot, const SceneContext& ctx, float* out, bool anti_aliased) {
  const int line_type = anti_aliased ? cv::LINE_AA : cv::LINE_8;
  std::memset(out, 0, raster::kFloats * sizeof(float));  // channels never drawn stay zero
  const AgentBatch& b = *in.batch;
  const SceneView view = b.scene(slot);

  // 8-bit images, as the reference draws (OpenCV anti-aliases only 8-bit
  // images), scaled to [0, 1] into the planar float channels.
  // Road: an interleaved 3-channel image, split into channels 0-2.
  cv::Mat road(raster::kSize, raster::kSize, CV_8UC3, cv::Scalar(0, 0, 0));
  std::vector<cv::Point> pts;
  for (int f = 0; f < ctx.num_features(); ++f) {
    const uint32_t p0 = ctx.point_offsets[f], p1 = ctx.point_offsets[f + 1];
    raster::Rgb colour = raster::road_colour(
        raster::roadgraph_type(static_cast<MapKind>(ctx.feature_kind[f]), ctx.feature_subtype[f])), lit;
    if (raster::signal_colour(current_signal(view, ctx.feature_row[f]), lit)) colour = lit;
    pts.clear();
    for (uint32_t p = p0; p < p1; ++p) {
      if (!drawable(ctx.px[p], ctx.py[p])) continue;
      pts.push_back(to_point(ctx.px[p], ctx.py[p]));
    }
    if (pts.empty()) continue;
    const auto kind = static_cast<MapKind>(ctx.feature_kind[f]);
    const bool closed = kind == MapKind::kCrosswalk || kind == MapKind::kSpeedBump || kind == MapKind::kDriveway;
    if (pts.size() == 1) pts.push_back(pts.front());  // a stop sign: one point, drawn as a dot
    const cv::Point* data = pts.data();
    const int n = static_cast<int>(pts.size());
    // Thickness 1, as the reference draws (raster.h: what the Embree width matches).
    cv::polylines(road, &data, &n, 1, closed, cv::Scalar(255 * colour[0], 255 * colour[1], 255 * colour[2]), 1, line_type,
                  kShiftBits);
  }
  const auto to_float = [out](const cv::Mat& u8, int ch) {
    cv::Mat dst(raster::kSize, raster::kSize, CV_32F, out + static_cast<std::size_t>(ch) * raster::kPixels);
    u8.convertTo(dst, CV_32F, 1.0 / 255.0);
  };
  cv::Mat planes[raster::kRoadChannels];
  cv::split(road, planes);
  for (int c = 0; c < raster::kRoadChannels; ++c) to_float(planes[c], c);

  // Boxes: one channel per history step, the target's and everyone else's.
  cv::Mat boxes[raster::kChannels];
  auto channel = [&](int ch) -> cv::Mat& {
    if (boxes[ch].empty()) boxes[ch] = cv::Mat::zeros(raster::kSize, raster::kSize, CV_8U);
    return boxes[ch];
  };
  const float length = b.length[static_cast<std::size_t>(slot)], width = b.width[static_cast<std::size_t>(slot)];
  for (int t = 0; t < kHistorySteps; ++t) {
    const std::size_t i = in.at(slot, t);
    if (!in.valid[i]) continue;
    draw_box(channel(raster::kTargetChannel0 + t), in.x[i], in.y[i], in.heading[i], length, width, line_type);
  }
  for (int a = 0; a < ctx.num_agents(); ++a)
    for (int t = 0; t < kHistorySteps; ++t) {
      const std::size_t i = ctx.at(a, t);
      if (!ctx.avalid[i]) continue;
      draw_box(channel(raster::kOthersChannel0 + t), ctx.ax[i], ctx.ay[i], ctx.aheading[i],
               ctx.agent_length[static_cast<std::size_t>(a)], ctx.agent_width[static_cast<std::size_t>(a)], line_type);
    }
  for (int ch = raster::kTargetChannel0; ch < raster::kChannels; ++ch)
    if (!boxes[ch].empty()) to_float(boxes[ch], ch);
}

}  // namespace trajrobust
