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

cv::Point to_point(float x, float y) {
  // OpenCV's pixel centres are at integer coordinates; raster.h's mapping gives centre coordinates.
  return {static_cast<int>(std::lround(raster::to_col(x) * kShiftScale)),
          static_cast<int>(std::lround(raster::to_row(y) * kShiftScale))};
}

void draw_box(cv::Mat& img, float cx, float cy, float heading, float length, float width, int line_type) {
  const float c = std::cos(heading), s = std::sin(heading);
  const float hl = 0.5f * std::max(length, raster::kMetresPerPixel), hw = 0.5f * std::max(width, raster::kMetresPerPixel);
  const cv::Point pts[4] = {to_point(cx + c * hl - s * hw, cy + s * hl + c * hw), to_point(cx + c * hl + s * hw, cy + s * hl - c * hw),
                            to_point(cx - c * hl + s * hw, cy - s * hl - c * hw), to_point(cx - c * hl - s * hw, cy - s * hl + c * hw)};
  cv::fillConvexPoly(img, pts, 4, cv::Scalar(1.0), line_type, kShiftBits);
}

}  // namespace

void rasterize_opencv(const ModelInput& in, int slot, const SceneContext& ctx, float* out, LineStyle style) {
  const int line_type = style == LineStyle::kAntiAliased ? cv::LINE_AA : cv::LINE_8;
  std::memset(out, 0, raster::kFloats * sizeof(float));
  const AgentBatch& b = *in.batch;
  const SceneView view = b.scene(slot);
  const Shard& sh = *view.shard;

  // Road: an interleaved 3-channel image, copied into the planar channels 0-2.
  cv::Mat road(raster::kSize, raster::kSize, CV_32FC3, cv::Scalar(0, 0, 0));
  const auto sig_feature = sh.column<int32_t>(shard::kSignalFeature);
  const int cur = view.current_step();
  std::vector<cv::Point> pts;
  for (int f = 0; f < ctx.num_features(); ++f) {
    const uint32_t p0 = ctx.point_offsets[f], p1 = ctx.point_offsets[f + 1];
    raster::Rgb colour = raster::road_colour(
        raster::roadgraph_type(static_cast<MapKind>(ctx.feature_kind[f]), ctx.feature_subtype[f]));
    const auto local = static_cast<int32_t>(ctx.feature_row[f] - view.feature_begin);
    for (uint32_t g = view.signal_begin; g < view.signal_end; ++g)
      if (sig_feature[g] == local) {
        raster::Rgb lit;
        if (raster::signal_colour(static_cast<SignalState>(sh.steps<uint8_t>(shard::kSignalState, g)[cur]), lit)) colour = lit;
      }
    pts.clear();
    for (uint32_t p = p0; p < p1; ++p) {
      if (!std::isfinite(ctx.px[p]) || !std::isfinite(ctx.py[p])) continue;
      pts.push_back(to_point(ctx.px[p], ctx.py[p]));
    }
    if (pts.empty()) continue;
    const auto kind = static_cast<MapKind>(ctx.feature_kind[f]);
    const bool closed = kind == MapKind::kCrosswalk || kind == MapKind::kSpeedBump || kind == MapKind::kDriveway;
    if (pts.size() == 1) pts.push_back(pts.front());  // a stop sign: one point, drawn as a dot
    const cv::Point* data = pts.data();
    const int n = static_cast<int>(pts.size());
    cv::polylines(road, &data, &n, 1, closed, cv::Scalar(colour[0], colour[1], colour[2]), 1, line_type, kShiftBits);
  }
  std::vector<cv::Mat> planes;
  cv::split(road, planes);
  for (int c = 0; c < raster::kRoadChannels; ++c)
    std::memcpy(out + static_cast<std::size_t>(c) * raster::kPixels, planes[c].ptr<float>(), raster::kPixels * sizeof(float));

  // Boxes: one channel per history step, the target's and everyone else's.
  auto channel = [&](int ch) { return cv::Mat(raster::kSize, raster::kSize, CV_32F, out + static_cast<std::size_t>(ch) * raster::kPixels); };
  const float length = b.length[static_cast<std::size_t>(slot)], width = b.width[static_cast<std::size_t>(slot)];
  for (int t = 0; t < kHistorySteps; ++t) {
    const std::size_t i = in.at(slot, t);
    if (!in.valid[i]) continue;
    cv::Mat m = channel(raster::kTargetChannel0 + t);
    draw_box(m, in.x[i], in.y[i], in.heading[i], length, width, line_type);
  }
  for (int a = 0; a < ctx.num_agents(); ++a)
    for (int t = 0; t < kHistorySteps; ++t) {
      const std::size_t i = ctx.at(a, t);
      if (!ctx.avalid[i]) continue;
      cv::Mat m = channel(raster::kOthersChannel0 + t);
      draw_box(m, ctx.ax[i], ctx.ay[i], ctx.aheading[i], ctx.agent_length[static_cast<std::size_t>(a)],
               ctx.agent_width[static_cast<std::size_t>(a)], line_type);
    }
}

}  // namespace trajrobust
