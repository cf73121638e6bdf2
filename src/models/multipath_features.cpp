// MultiPath++'s input encoding: target states and their changes, the nearest
// other agents, the nearest road segments.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "trajrobust/features.h"
#include "trajrobust/raster.h"

namespace trajrobust {

void multipath_features(const ModelInput& in, int slot, const MultipathConfig& c, SceneContext& ctx, MultipathInputs& out) {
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

  ctx.build(in, slot, std::max(c.road_radius_m, raster::kContextRadius));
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

  // Road segments: consecutive point pairs, nearest first, within the radius.
  const SceneView view = b.scene(slot);
  const Shard& sh = *view.shard;
  const auto sig_feature = sh.column<int32_t>(shard::kSignalFeature);
  struct Seg {
    float d;
    int feature;
    uint32_t p;
  };
  std::vector<Seg> segs;
  const float r2 = c.road_radius_m * c.road_radius_m;
  for (int f = 0; f < ctx.num_features(); ++f) {
    const uint32_t p0 = ctx.point_offsets[f], p1 = ctx.point_offsets[f + 1];
    for (uint32_t p = p0; p < p1; ++p) {
      const uint32_t q = p + 1 < p1 ? p + 1 : p;  // a one-point feature is a zero-length segment
      if (q == p && p1 - p0 > 1) break;
      // Distance from the target (the origin) to the segment.
      const float ax = ctx.px[p], ay = ctx.py[p], dx = ctx.px[q] - ax, dy = ctx.py[q] - ay;
      const float len2 = dx * dx + dy * dy;
      const float u = len2 > 0 ? std::clamp(-(ax * dx + ay * dy) / len2, 0.f, 1.f) : 0.f;
      const float cx = ax + u * dx, cy = ay + u * dy, d2 = cx * cx + cy * cy;
      if (d2 <= r2 && std::isfinite(d2)) segs.push_back({d2, f, p});
    }
  }
  const int keep = std::min<int>(static_cast<int>(segs.size()), c.max_segments);
  std::partial_sort(segs.begin(), segs.begin() + keep, segs.end(), [](const Seg& x, const Seg& y) {
    return x.d != y.d ? x.d < y.d : (x.feature != y.feature ? x.feature < y.feature : x.p < y.p);
  });
  out.n_segments = keep;
  const int cur = view.current_step();
  for (int k = 0; k < keep; ++k) {
    const Seg& sg = segs[static_cast<std::size_t>(k)];
    const uint32_t p1 = ctx.point_offsets[sg.feature + 1];
    const uint32_t q = sg.p + 1 < p1 ? sg.p + 1 : sg.p;
    float* f = &out.segments[static_cast<std::size_t>(k) * kMpSegmentFeatures];
    const float x0 = ctx.px[sg.p], y0 = ctx.py[sg.p], x1 = ctx.px[q], y1 = ctx.py[q];
    const float len = std::hypot(x1 - x0, y1 - y0);
    f[0] = x0 * c.position_scale;
    f[1] = y0 * c.position_scale;
    f[2] = x1 * c.position_scale;
    f[3] = y1 * c.position_scale;
    f[4] = len > 0 ? (x1 - x0) / len : 1.f;
    f[5] = len > 0 ? (y1 - y0) / len : 0.f;
    f[6] = len * c.position_scale;
    f[7 + raster::roadgraph_type(static_cast<MapKind>(ctx.feature_kind[sg.feature]), ctx.feature_subtype[sg.feature])] = 1.f;
    const auto local = static_cast<int32_t>(ctx.feature_row[sg.feature] - view.feature_begin);
    for (uint32_t g = view.signal_begin; g < view.signal_end; ++g)
      if (sig_feature[g] == local) {
        raster::Rgb rgb;
        if (raster::signal_colour(static_cast<SignalState>(sh.steps<uint8_t>(shard::kSignalState, g)[cur]), rgb))
          f[28 + (rgb[1] > 0 ? (rgb[0] > 0 ? 1 : 2) : 0)] = 1.f;  // stop, caution, go
      }
  }
}

}  // namespace trajrobust
