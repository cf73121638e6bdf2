// MultiPath++'s input encoding: target states and their changes, the nearest
// other agents, the nearest road segments.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "trajrobust/features.h"
#include "trajrobust/raster.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {

void multipath_features(const ModelInput& in, int slot, const MultipathConfig& c, SceneContext& ctx, MultipathInputs& out,
                        SegmentQuery query) {
  const AgentBatch& b = *in.batch;
  const auto s = static_cast<std::size_t>(slot);
  out.target.assign(static_cast<std::size_t>(kHistorySteps) * kMpTargetFeatures, 0.f);
  out.agents.assign(static_cast<std::size_t>(c.max_agents) * kMpAgentFeatures, 0.f);
  out.segments.assign(static_cast<std::size_t>(c.max_segments) * kMpSegmentFeatures, 0.f);
  const int type = std::min<int>(b.type[s], kAgentTypeCount - 1);

  // Target: state per step, and its change from the previous step.
  float prev[5] = {0, 0, 0, 0, 0};  // x, y, heading, speed, valid
  for (int t = 0; t < kHistorySteps; ++t) {
    float* f = &out.target[static_cast<std::size_t>(t) * kMpTargetFeatures];
    const std::size_t i = in.at(slot, t);
    f[8 + type] = 1.f;
    const float v = in.valid[i] ? 1.f : 0.f;
    float cur[5] = {0, 0, 0, 0, v};
    if (v > 0) {
      cur[0] = in.x[i] * c.position_scale;
      cur[1] = in.y[i] * c.position_scale;
      cur[2] = in.heading[i];
      cur[3] = std::hypot(in.vx[i], in.vy[i]) * c.velocity_scale;
      f[0] = cur[0];
      f[1] = cur[1];
      f[2] = std::cos(cur[2]);
      f[3] = std::sin(cur[2]);
      f[4] = cur[3];
      f[5] = b.width[s] * c.size_scale;
      f[6] = b.length[s] * c.size_scale;
      f[7] = 1.f;
    }
    if (t > 0 && v > 0 && prev[4] > 0) {
      f[13] = cur[0] - prev[0];
      f[14] = cur[1] - prev[1];
      f[15] = std::remainder(cur[2] - prev[2], 6.2831853f);
      f[16] = cur[3] - prev[3];
    }
    f[17] = t > 0 ? v - prev[4] : 0.f;
    std::copy(cur, cur + 5, prev);
  }
  if (!in.observed(slot)) return;

  ctx.build(in, slot, raster::kContextRadius, /*with_map=*/false);
  // Other agents at their last observation, nearest first.
  std::vector<std::pair<float, int>> near;
  std::vector<int> last(static_cast<std::size_t>(ctx.num_agents()), -1);
  for (int a = 0; a < ctx.num_agents(); ++a) {
    for (int t = kCurrentStep; t >= 0; --t)
      if (ctx.avalid[ctx.at(a, t)]) {
        last[static_cast<std::size_t>(a)] = t;
        break;
      }
    const std::size_t i = ctx.at(a, last[static_cast<std::size_t>(a)]);
    near.emplace_back(std::hypot(ctx.ax[i], ctx.ay[i]), a);
  }
  std::sort(near.begin(), near.end());
  out.n_agents = std::min<int>(static_cast<int>(near.size()), c.max_agents);
  for (int k = 0; k < out.n_agents; ++k) {
    const int a = near[static_cast<std::size_t>(k)].second;
    const int l = last[static_cast<std::size_t>(a)];
    const std::size_t i = ctx.at(a, l);
    int first = l, observed = 0;
    for (int t = 0; t < kHistorySteps; ++t)
      if (ctx.avalid[ctx.at(a, t)]) {
        first = std::min(first, t);
        ++observed;
      }
    float* f = &out.agents[static_cast<std::size_t>(k) * kMpAgentFeatures];
    f[0] = ctx.ax[i] * c.position_scale;
    f[1] = ctx.ay[i] * c.position_scale;
    f[2] = std::cos(ctx.aheading[i]);
    f[3] = std::sin(ctx.aheading[i]);
    f[4] = ctx.avx[i] * c.velocity_scale;
    f[5] = ctx.avy[i] * c.velocity_scale;
    f[6] = ctx.agent_width[static_cast<std::size_t>(a)] * c.size_scale;
    f[7] = ctx.agent_length[static_cast<std::size_t>(a)] * c.size_scale;
    f[8 + std::min<int>(ctx.agent_type[static_cast<std::size_t>(a)], kAgentTypeCount - 1)] = 1.f;
    f[13] = static_cast<float>(observed) / kHistorySteps;
    f[14] = (ctx.ax[i] - ctx.ax[ctx.at(a, first)]) * c.position_scale;
    f[15] = (ctx.ay[i] - ctx.ay[ctx.at(a, first)]) * c.position_scale;
  }

  // Road segments: the nearest max_segments within the radius.
  thread_local std::vector<NearSegment> segs;
  nearest_segments(in, slot, c.road_radius_m, query, segs, static_cast<std::size_t>(std::max(c.max_segments, 0)));
  const int keep = std::min<int>(static_cast<int>(segs.size()), c.max_segments);
  out.n_segments = keep;
  const SceneView view = b.scene(slot);
  const Shard& sh = *view.shard;
  const auto kind = sh.column<uint8_t>(shard::kFeatureKind);
  const auto subtype = sh.column<uint8_t>(shard::kFeatureSubtype);
  for (int k = 0; k < keep; ++k) {
    const NearSegment& sg = segs[static_cast<std::size_t>(k)];
    float* f = &out.segments[static_cast<std::size_t>(k) * kMpSegmentFeatures];
    const float len = std::hypot(sg.x1 - sg.x0, sg.y1 - sg.y0);
    f[0] = sg.x0 * c.position_scale;
    f[1] = sg.y0 * c.position_scale;
    f[2] = sg.x1 * c.position_scale;
    f[3] = sg.y1 * c.position_scale;
    f[4] = len > 0 ? (sg.x1 - sg.x0) / len : 1.f;
    f[5] = len > 0 ? (sg.y1 - sg.y0) / len : 0.f;
    f[6] = len * c.position_scale;
    f[7 + raster::roadgraph_type(static_cast<MapKind>(kind[sg.feature]), subtype[sg.feature])] = 1.f;
    raster::Rgb rgb;
    if (raster::signal_colour(current_signal(view, sg.feature), rgb)) f[28 + (rgb[1] > 0 ? (rgb[0] > 0 ? 1 : 2) : 0)] = 1.f;  // stop, caution, go
  }
}

void nearest_segments(const ModelInput& in, int slot, float radius, SegmentQuery query, std::vector<NearSegment>& out,
                      std::size_t limit) {
  out.clear();
  if (in.map_removed() || limit == 0) return;
  const auto& k = kernels::kernels();
  const SceneView view = in.batch->scene(slot);
  const Shard& sh = *view.shard;
  const float* gx = sh.column<float>(shard::kPointX).data();
  const float* gy = sh.column<float>(shard::kPointY).data();
  const kernels::Frame fr = in.frame[static_cast<std::size_t>(slot)];
  const float r2 = radius * radius;
  // The exact test both queries share: a run of consecutive points [p0, p1]
  // of one feature goes into the agent frame in one call (the map context's
  // kernel, lane-exact, so a point's coordinates do not depend on its run),
  // then each segment's distance to the target at the origin.
  thread_local std::vector<float> lx, ly;
  const auto consider_run = [&](uint32_t feature, uint32_t p0, uint32_t p1) {
    const std::size_t n = p1 - p0 + 1;
    lx.resize(n);
    ly.resize(n);
    k.to_frame(gx + p0, gy + p0, lx.data(), ly.data(), n, fr);
    const auto consider = [&](uint32_t p, uint32_t q) {
      if (!usable_map_point(gx[p], gy[p]) || !usable_map_point(gx[q], gy[q])) return;
      const float x0 = lx[p - p0], y0 = ly[p - p0], x1 = lx[q - p0], y1 = ly[q - p0];
      const float dx = x1 - x0, dy = y1 - y0;
      const float len2 = dx * dx + dy * dy;
      const float u = len2 > 0 ? std::clamp(-(x0 * dx + y0 * dy) / len2, 0.f, 1.f) : 0.f;
      const float cx = x0 + u * dx, cy = y0 + u * dy, d2 = cx * cx + cy * cy;
      if (d2 <= r2 && std::isfinite(d2)) out.push_back({d2, x0, y0, x1, y1, feature, p, q});
    };
    if (p0 == p1) consider(p0, p0);
    for (uint32_t p = p0; p < p1; ++p) consider(p, p + 1);
  };
  if (query == SegmentQuery::kScan) {
    const auto pt_off = sh.column<uint32_t>(shard::kFeaturePointOffsets);
    for (uint32_t ft = view.feature_begin; ft < view.feature_end; ++ft) {
      if (!in.keep_map_feature(slot, ft)) continue;
      const uint32_t p0 = pt_off[ft], p1 = pt_off[ft + 1];
      if (p1 > p0) consider_run(ft, p0, p1 - 1);
    }
  } else {
    const auto held = road_scene(in, slot);
    const RoadScene& road = *held;
    thread_local std::vector<uint8_t> keep;
    thread_local std::vector<uint32_t> ids;
    if (!map_keep_mask(in, slot, road, keep)) return;
    ids.clear();
    road.query(fr.x0, fr.y0, radius, ids);
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    for (uint32_t id : ids) {
      const RoadScene::Segment& sg = road.segment(id);
      if (sg.closing || (!keep.empty() && !keep[sg.feature])) continue;
      consider_run(view.feature_begin + sg.feature, sg.point, sg.point_end);
    }
  }
  // (d2, feature, point) is a strict total order, so the nearest `limit` come
  // out the same, in the same order, as the first `limit` of a full sort.
  const auto nearer = [](const NearSegment& x, const NearSegment& y) {
    return x.d2 != y.d2 ? x.d2 < y.d2 : (x.feature != y.feature ? x.feature < y.feature : x.point < y.point);
  };
  // The `limit` nearest by selection, then only they sorted: a partial_sort's
  // heap over every candidate was 6.5% of BM_Model/engine_int8/multipath.
  if (out.size() > limit) {
    std::nth_element(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(limit - 1), out.end(), nearer);
    out.resize(limit);
  }
  std::sort(out.begin(), out.end(), nearer);
}

}  // namespace trajrobust
