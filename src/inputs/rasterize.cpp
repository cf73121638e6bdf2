// One target's whole raster: the road channels from the chosen rasteriser,
// then the agent boxes from the scan converter (kernels::draw_box).
#include <algorithm>
#include <cmath>
#include <cstring>

#include "trajrobust/error.h"
#include "trajrobust/model_input.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {

void to_channels_last(const RasterCanvas& canvas, float* out) {
  kernels::kernels().interleave(canvas.data.data(), raster::kPixels, raster::kChannels, raster::kPixels, out);
}

std::size_t to_patches(const RasterCanvas& canvas, int k, float* out, kernels::PatchBlock* blocks) {
  if (k <= 0 || raster::kSize % k != 0) throw Error("internal: to_patches with a patch side that does not divide the raster");
  const auto K = static_cast<std::size_t>(k);
  // One patch row's k floats; MotionCNN's k = 4 as a fixed-size copy.
  const auto copy_row = [K](float* dst, const float* src) {
    if (K == 4)
      std::memcpy(dst, src, 4 * sizeof(float));
    else
      std::memcpy(dst, src, K * sizeof(float));
  };
  std::size_t used = 0;
  for (int ch = 0; ch < raster::kChannels; ++ch) {
    const kernels::PixelRect& r = canvas.ink.bounds[static_cast<std::size_t>(ch)];
    kernels::PatchBlock& b = blocks[ch];
    b = kernels::PatchBlock{};
    b.offset = used;
    if (r.empty() || canvas.data.size() != raster::kFloats) continue;
    b.i0 = r.r0 / k;
    b.i1 = (r.r1 + k - 1) / k;
    b.j0 = r.c0 / k;
    b.j1 = (r.c1 + k - 1) / k;
    const auto cols = static_cast<std::size_t>(b.j1 - b.j0);
    const float* plane = canvas.data.data() + static_cast<std::size_t>(ch) * raster::kPixels;
    float* dst = out + used;
    for (int i = b.i0; i < b.i1; ++i, dst += cols * K * K)
      for (std::size_t ky = 0; ky < K; ++ky) {
        const float* row = plane + (static_cast<std::size_t>(i) * K + ky) * raster::kSize + static_cast<std::size_t>(b.j0) * K;
        for (std::size_t j = 0; j < cols; ++j) copy_row(dst + j * K * K + ky * K, row + j * K);
      }
    used += static_cast<std::size_t>(b.i1 - b.i0) * cols * K * K;
  }
  return used;
}

void grow(kernels::PixelRect& r, const kernels::PixelRect& add) {
  if (add.empty()) return;
  if (r.empty()) {
    r = add;
    return;
  }
  r.c0 = std::min(r.c0, add.c0);
  r.c1 = std::max(r.c1, add.c1);
  r.r0 = std::min(r.r0, add.r0);
  r.r1 = std::max(r.r1, add.r1);
}

void RasterInk::add(int channel, const kernels::PixelRect& r) {
  if (r.empty()) return;
  grow(bounds[static_cast<std::size_t>(channel)], r);
  rects.push_back({channel, r});
}

void draw_boxes(const ModelInput& in, int slot, const SceneContext& ctx, float* out, RasterInk* ink) {
  const auto& k = kernels::kernels();
  const auto box = [](float x, float y, float heading, float length, float width) {
    kernels::BoxPx b;
    b.cx = raster::to_col(x);
    b.cy = raster::to_row(y);
    b.ux = std::cos(heading);
    b.uy = -std::sin(heading);  // rows grow downwards
    b.half_length = 0.5f * std::max(length, raster::kMetresPerPixel) / raster::kMetresPerPixel;
    b.half_width = 0.5f * std::max(width, raster::kMetresPerPixel) / raster::kMetresPerPixel;
    return b;
  };
  const auto channel = [out](int ch) { return out + static_cast<std::size_t>(ch) * raster::kPixels; };
  if (!ink)
    for (int ch = raster::kTargetChannel0; ch < raster::kChannels; ++ch) std::memset(channel(ch), 0, raster::kPixels * sizeof(float));
  const auto draw = [&](int ch, const kernels::BoxPx& bx) {
    const kernels::PixelRect drawn = k.draw_box(channel(ch), raster::kSize, bx);
    if (ink) ink->add(ch, drawn);
  };
  const AgentBatch& b = *in.batch;
  const float length = b.length[static_cast<std::size_t>(slot)], width = b.width[static_cast<std::size_t>(slot)];
  for (int t = 0; t < kHistorySteps; ++t) {
    const std::size_t i = in.at(slot, t);
    if (in.valid[i]) draw(raster::kTargetChannel0 + t, box(in.x[i], in.y[i], in.heading[i], length, width));
  }
  for (int a = 0; a < ctx.num_agents(); ++a)
    for (int t = 0; t < kHistorySteps; ++t) {
      const std::size_t i = ctx.at(a, t);
      if (ctx.avalid[i])
        draw(raster::kOthersChannel0 + t, box(ctx.ax[i], ctx.ay[i], ctx.aheading[i], ctx.agent_length[static_cast<std::size_t>(a)],
                                              ctx.agent_width[static_cast<std::size_t>(a)]));
    }
}

RasterBackend parse_raster_backend(std::string_view text, std::string_view what) {
  if (text == "embree") return RasterBackend::kEmbree;
  if (text == "embree-rays") return RasterBackend::kEmbreeRays;
  if (text == "opencv") return RasterBackend::kOpenCv;
  if (text == "opencv-aa") return RasterBackend::kOpenCvAA;
  throw Error(std::string(what) + ": unknown rasteriser '" + std::string(text) + "' (embree, embree-rays, opencv, opencv-aa)");
}

std::string_view raster_backend_name(RasterBackend b) {
  switch (b) {
    case RasterBackend::kEmbree: return "embree";
    case RasterBackend::kEmbreeRays: return "embree-rays";
    case RasterBackend::kOpenCv: return "opencv";
    case RasterBackend::kOpenCvAA: return "opencv-aa";
  }
  return "embree";
}

void rasterize(const ModelInput& in, int slot, RasterBackend backend, SceneContext& ctx, float* out) {
  if (backend == RasterBackend::kOpenCv || backend == RasterBackend::kOpenCvAA) {
    ctx.build(in, slot, raster::kContextRadius);
    rasterize_opencv(in, slot, ctx, out, backend == RasterBackend::kOpenCvAA);
    return;
  }
  rasterize_embree(in, slot, *road_scene(in, slot), ctx, out, backend == RasterBackend::kEmbreeRays);
}

void rasterize_embree(const ModelInput& in, int slot, const RoadScene& road, SceneContext& ctx, float* out, bool rays, RasterInk* ink) {
  ctx.build(in, slot, raster::kContextRadius, /*with_map=*/false);
  thread_local std::vector<uint8_t> keep;
  if (map_keep_mask(in, slot, road, keep)) {
    const uint8_t* k = keep.empty() ? nullptr : keep.data();
    if (rays) {
      road.draw_rays(in.frame[static_cast<std::size_t>(slot)], k, out);
      if (ink)
        for (int ch = 0; ch < raster::kRoadChannels; ++ch) ink->add(ch, kWholeChannel);
    } else {
      road.draw(in.frame[static_cast<std::size_t>(slot)], k, out, ink);
    }
  } else if (!ink) {
    std::memset(out, 0, raster::kRoadChannels * raster::kPixels * sizeof(float));
  }
  draw_boxes(in, slot, ctx, out, ink);
}

void rasterize(const ModelInput& in, int slot, RasterBackend backend, SceneContext& ctx, RasterCanvas& canvas) {
  if (canvas.data.size() != raster::kFloats) {
    canvas.data.assign(raster::kFloats, 0.f);
    canvas.ink.clear();
  }
  float* out = canvas.data.data();
  const auto& kt = kernels::kernels();
  for (const RasterInk::Rect& k : canvas.ink.rects)  // back to zero where the last raster drew
    kt.zero_rows(out + rect_offset(k.r, k.channel), raster::kSize, k.r.height(), k.r.width());
  canvas.ink.clear();
  if (backend == RasterBackend::kEmbree || backend == RasterBackend::kEmbreeRays) {
    rasterize_embree(in, slot, *road_scene(in, slot), ctx, out, backend == RasterBackend::kEmbreeRays, &canvas.ink);
    return;
  }
  rasterize(in, slot, backend, ctx, out);
  for (int ch = 0; ch < raster::kChannels; ++ch) canvas.ink.add(ch, kWholeChannel);
}

}  // namespace trajrobust
