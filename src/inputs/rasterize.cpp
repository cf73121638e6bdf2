// One target's whole raster: the road channels from the chosen rasteriser,
// then the agent boxes from the scan converter (kernels::draw_box).
#include <algorithm>
#include <atomic>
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

namespace {

uint64_t new_layer_version() {
  static std::atomic<uint64_t> next{0};
  return ++next;
}

kernels::BoxPx box_px(float x, float y, float heading, float length, float width) {
  kernels::BoxPx b;
  b.cx = raster::to_col(x);
  b.cy = raster::to_row(y);
  b.ux = std::cos(heading);
  b.uy = -std::sin(heading);  // rows grow downwards
  b.half_length = 0.5f * std::max(length, raster::kMetresPerPixel) / raster::kMetresPerPixel;
  b.half_width = 0.5f * std::max(width, raster::kMetresPerPixel) / raster::kMetresPerPixel;
  return b;
}

// The target's boxes (channels 3-13), one per valid history step.
void collect_target_boxes(const ModelInput& in, int slot, std::vector<ChannelBox>& target) {
  target.clear();
  const AgentBatch& b = *in.batch;
  const float length = b.length[static_cast<std::size_t>(slot)], width = b.width[static_cast<std::size_t>(slot)];
  for (int t = 0; t < kHistorySteps; ++t) {
    const std::size_t i = in.at(slot, t);
    if (in.valid[i]) target.push_back({raster::kTargetChannel0 + t, box_px(in.x[i], in.y[i], in.heading[i], length, width)});
  }
}

// The other agents' boxes (14-24): each agent's valid steps in turn.
void collect_other_boxes(const SceneContext& ctx, std::vector<ChannelBox>& others) {
  others.clear();
  for (int a = 0; a < ctx.num_agents(); ++a)
    for (int t = 0; t < kHistorySteps; ++t) {
      const std::size_t i = ctx.at(a, t);
      if (ctx.avalid[i])
        others.push_back({raster::kOthersChannel0 + t, box_px(ctx.ax[i], ctx.ay[i], ctx.aheading[i],
                                                              ctx.agent_length[static_cast<std::size_t>(a)],
                                                              ctx.agent_width[static_cast<std::size_t>(a)])});
    }
}

// Whether SceneContext::build gives target `slot` of `a` and of `b` the same
// other agents without building either: it reads of an input only the batch,
// the target's frame and frame heading, and the agent filter (none on either).
bool same_other_agents(const ModelInput& a, const ModelInput& b, int slot) {
  const auto s = static_cast<std::size_t>(slot);
  return a.batch == b.batch && !a.perturbation.spec().keep_other_agent && !b.perturbation.spec().keep_other_agent &&
         std::memcmp(&a.frame[s], &b.frame[s], sizeof(kernels::Frame)) == 0 &&
         std::memcmp(&a.frame_heading[s], &b.frame_heading[s], sizeof(float)) == 0;
}

void draw_box_list(const std::vector<ChannelBox>& boxes, float* out, RasterInk* ink) {
  const auto& k = kernels::kernels();
  for (const ChannelBox& b : boxes) {
    const kernels::PixelRect drawn = k.draw_box(out + static_cast<std::size_t>(b.channel) * raster::kPixels, raster::kSize, b.box);
    if (ink) ink->add(b.channel, drawn);
  }
}

// The road channels of `road` in `frame` (keep: null for every feature).
void draw_road(const RoadScene& road, const kernels::Frame& frame, const uint8_t* keep, bool rays, float* out, RasterInk* ink) {
  if (rays) {
    road.draw_rays(frame, keep, out);
    if (ink)
      for (int ch = 0; ch < raster::kRoadChannels; ++ch) ink->add(ch, kWholeChannel);
  } else {
    road.draw(frame, keep, out, ink);
  }
}

bool same_boxes(const std::vector<ChannelBox>& a, const std::vector<ChannelBox>& b) {
  static_assert(sizeof(ChannelBox) == sizeof(int) + 6 * sizeof(float), "ChannelBox compares by its bytes: no padding");
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(ChannelBox)) == 0);
}

bool same_road(const RasterPlan& plan, const RasterCanvas::RoadKey& key) {
  if (!plan.road) return key.road == nullptr;
  return key.road == plan.road.get() && !key.alive.expired() && key.rays == plan.rays &&
         std::memcmp(&key.frame, &plan.frame, sizeof(kernels::Frame)) == 0 && key.keep == plan.keep;
}

// Which of the plan's layers the canvas holds already.
std::array<bool, RasterCanvas::kLayers> held_layers(const RasterPlan& plan, const RasterCanvas& canvas) {
  return {canvas.layers[0].held && same_road(plan, canvas.road_key), canvas.layers[1].held && same_boxes(plan.target, canvas.target_key),
          canvas.layers[2].held && same_boxes(plan.others, canvas.others_key)};
}

}  // namespace

void draw_boxes(const ModelInput& in, int slot, const SceneContext& ctx, float* out, RasterInk* ink) {
  if (!ink)
    for (int ch = raster::kTargetChannel0; ch < raster::kChannels; ++ch)
      std::memset(out + static_cast<std::size_t>(ch) * raster::kPixels, 0, raster::kPixels * sizeof(float));
  std::vector<ChannelBox> boxes;
  collect_target_boxes(in, slot, boxes);
  draw_box_list(boxes, out, ink);
  collect_other_boxes(ctx, boxes);
  draw_box_list(boxes, out, ink);
}

void plan_raster(const ModelInput& in, int slot, bool rays, SceneContext& ctx, RasterPlan& plan, const RasterPlan* others) {
  plan.rays = rays;
  plan.road.reset();
  plan.keep.clear();
  plan.frame = in.frame[static_cast<std::size_t>(slot)];
  if (!in.map_removed()) {
    std::shared_ptr<const RoadScene> road = road_scene(in, slot);
    if (map_keep_mask(in, slot, *road, plan.keep)) plan.road = std::move(road);
  }
  collect_target_boxes(in, slot, plan.target);
  if (others) {
    plan.others = others->others;
  } else {
    ctx.build(in, slot, raster::kContextRadius, /*with_map=*/false);
    collect_other_boxes(ctx, plan.others);
  }
}

int redraw_cost(const RasterPlan& plan, const RasterCanvas& canvas) {
  // Drawing the road costs about three times all the boxes of a raster
  // (docs/benchmarks.md), and the other agents' boxes far outnumber the target's.
  const std::array<bool, RasterCanvas::kLayers> held = held_layers(plan, canvas);
  return (held[0] ? 0 : (plan.road ? 40 : 2)) + (held[1] ? 0 : 1) + (held[2] ? 0 : 12);
}

void draw_plan(const RasterPlan& plan, RasterCanvas& canvas) {
  if (canvas.data.size() != raster::kFloats) {
    canvas.data.assign(raster::kFloats, 0.f);
    canvas.forget();
  }
  float* out = canvas.data.data();
  const auto& kt = kernels::kernels();
  const std::array<bool, RasterCanvas::kLayers> held = held_layers(plan, canvas);
  for (int layer = 0; layer < RasterCanvas::kLayers; ++layer) {
    RasterCanvas::Layer& l = canvas.layers[static_cast<std::size_t>(layer)];
    if (held[static_cast<std::size_t>(layer)]) continue;
    for (const RasterInk::Rect& k : l.ink.rects)  // back to zero where the layer drew last
      kt.zero_rows(out + rect_offset(k.r, k.channel), raster::kSize, k.r.height(), k.r.width());
    l.ink.clear();
    if (layer == 0) {
      if (plan.road) draw_road(*plan.road, plan.frame, plan.keep.empty() ? nullptr : plan.keep.data(), plan.rays, out, &l.ink);
      canvas.road_key = {plan.rays, plan.road.get(), plan.road, plan.frame, plan.keep};
    } else if (layer == 1) {
      draw_box_list(plan.target, out, &l.ink);
      canvas.target_key = plan.target;
    } else {
      draw_box_list(plan.others, out, &l.ink);
      canvas.others_key = plan.others;
    }
    l.held = true;
    l.version = new_layer_version();
  }
  canvas.ink.clear();
  for (const RasterCanvas::Layer& l : canvas.layers) {
    canvas.ink.rects.insert(canvas.ink.rects.end(), l.ink.rects.begin(), l.ink.rects.end());
    for (std::size_t ch = 0; ch < raster::kChannels; ++ch) grow(canvas.ink.bounds[ch], l.ink.bounds[ch]);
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
  if (map_keep_mask(in, slot, road, keep))
    draw_road(road, in.frame[static_cast<std::size_t>(slot)], keep.empty() ? nullptr : keep.data(), rays, out, ink);
  else if (!ink)
    std::memset(out, 0, raster::kRoadChannels * raster::kPixels * sizeof(float));
  draw_boxes(in, slot, ctx, out, ink);
}

void rasterize(const ModelInput& in, int slot, RasterBackend backend, SceneContext& ctx, RasterCanvas& canvas) {
  if (backend == RasterBackend::kEmbree || backend == RasterBackend::kEmbreeRays) {
    thread_local RasterPlan plan;
    plan_raster(in, slot, backend == RasterBackend::kEmbreeRays, ctx, plan);
    draw_plan(plan, canvas);
    plan.road.reset();  // the canvas holds the index weakly, and so does a thread's plan between rasters
    return;
  }
  if (canvas.data.size() != raster::kFloats) canvas.data.assign(raster::kFloats, 0.f);
  canvas.forget();
  for (RasterCanvas::Layer& l : canvas.layers) l.version = new_layer_version();
  rasterize(in, slot, backend, ctx, canvas.data.data());
  // Whole channels, in the canvas's ink and its layers': the next Embree raster clears every layer entirely.
  for (int ch = 0; ch < raster::kChannels; ++ch) {
    canvas.ink.add(ch, kWholeChannel);
    canvas.layers[static_cast<std::size_t>(raster_layer(ch))].ink.add(ch, kWholeChannel);
  }
}

void rasterize_each(std::span<const ModelInput* const> inputs, int slot, RasterBackend backend, SceneContext& ctx,
                    RasterCanvas& canvas, const std::function<void(std::size_t)>& visit) {
  if (backend != RasterBackend::kEmbree && backend != RasterBackend::kEmbreeRays) {
    for (std::size_t k = 0; k < inputs.size(); ++k) {
      if (!inputs[k]->observed(slot)) continue;
      rasterize(*inputs[k], slot, backend, ctx, canvas);
      visit(k);
    }
    return;
  }
  thread_local std::vector<RasterPlan> plans;
  thread_local std::vector<std::size_t> todo;
  if (plans.size() < inputs.size()) plans.resize(inputs.size());
  todo.clear();
  for (std::size_t k = 0; k < inputs.size(); ++k) {
    if (!inputs[k]->observed(slot)) continue;
    const RasterPlan* others = nullptr;  // an earlier input's other agents, where they are certainly the same
    for (std::size_t j : todo)
      if (same_other_agents(*inputs[j], *inputs[k], slot)) {
        others = &plans[j];
        break;
      }
    plan_raster(*inputs[k], slot, backend == RasterBackend::kEmbreeRays, ctx, plans[k], others);
    todo.push_back(k);
  }
  while (!todo.empty()) {
    std::size_t best = 0;
    int best_cost = redraw_cost(plans[todo[0]], canvas);
    for (std::size_t j = 1; j < todo.size() && best_cost > 0; ++j) {
      const int c = redraw_cost(plans[todo[j]], canvas);
      if (c < best_cost) {
        best = j;
        best_cost = c;
      }
    }
    const std::size_t k = todo[best];
    todo.erase(todo.begin() + static_cast<std::ptrdiff_t>(best));
    draw_plan(plans[k], canvas);
    visit(k);
  }
  for (std::size_t k = 0; k < inputs.size(); ++k) plans[k].road.reset();  // as rasterize(): no index kept alive by a thread's plans
}

}  // namespace trajrobust
