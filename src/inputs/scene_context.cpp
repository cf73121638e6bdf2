// The other agents and the map around one target, in its agent frame.
#include "trajrobust/scene_context.h"

#include <cmath>

namespace trajrobust {

namespace {

float wrap(float a) { return std::remainder(a, 2.0f * 3.14159265358979f); }

}  // namespace

SignalState current_signal(const SceneView& view, uint32_t feature_row) {
  const Shard& sh = *view.shard;
  const auto sig_feature = sh.column<int32_t>(shard::kSignalFeature);
  const auto local = static_cast<int32_t>(feature_row - view.feature_begin);
  SignalState out = SignalState::kUnknown;
  for (uint32_t g = view.signal_begin; g < view.signal_end; ++g)
    if (sig_feature[g] == local) {
      const auto s = static_cast<SignalState>(sh.steps<uint8_t>(shard::kSignalState, g)[view.current_step()]);
      if (s != SignalState::kUnknown) out = s;
    }
  return out;
}

void SceneContext::build(const ModelInput& in, int slot, float radius, bool with_map) {
  const auto& k = kernels::kernels();
  const AgentBatch& b = *in.batch;
  const SceneView view = b.scene(slot);
  const Shard& sh = *view.shard;
  const uint32_t self = b.refs[static_cast<std::size_t>(slot)].agent;
  const kernels::Frame f = in.frame[static_cast<std::size_t>(slot)];
  const float h = in.frame_heading[static_cast<std::size_t>(slot)];
  const float r2 = radius * radius;

  agent_row.clear();
  agent_type.clear();
  agent_width.clear();
  agent_length.clear();
  for (auto* v : {&ax, &ay, &aheading, &avx, &avy}) v->clear();
  avalid.clear();
  const auto type = sh.column<uint8_t>(shard::kAgentType);
  const auto width = sh.column<float>(shard::kAgentWidth);
  const auto length = sh.column<float>(shard::kAgentLength);
  for (uint32_t a = view.agent_begin; a < view.agent_end; ++a) {
    if (a == self || !in.keep_other_agent(slot, a)) continue;
    const uint8_t* ok = sh.steps<uint8_t>(shard::kAgentValid, a);
    int last = -1;
    for (int t = kCurrentStep; t >= 0; --t)
      if (ok[t]) {
        last = t;
        break;
      }
    if (last < 0) continue;
    const float* x = sh.steps<float>(shard::kAgentX, a);
    const float* y = sh.steps<float>(shard::kAgentY, a);
    const float dx = x[last] - f.x0, dy = y[last] - f.y0;
    if (dx * dx + dy * dy > r2) continue;
    const int n = num_agents();
    agent_row.push_back(a);
    agent_type.push_back(type[a]);
    agent_width.push_back(width[a]);
    agent_length.push_back(length[a]);
    const std::size_t o = static_cast<std::size_t>(n) * kHistorySteps, size = o + kHistorySteps;
    for (auto* v : {&ax, &ay, &aheading, &avx, &avy}) v->resize(size);
    avalid.resize(size);
    k.to_frame(x, y, &ax[o], &ay[o], kHistorySteps, f);
    k.rotate(sh.steps<float>(shard::kAgentVx, a), sh.steps<float>(shard::kAgentVy, a), &avx[o], &avy[o], kHistorySteps,
             f.cos_h, -f.sin_h);
    const float* hd = sh.steps<float>(shard::kAgentHeading, a);
    for (int t = 0; t < kHistorySteps; ++t) {
      avalid[o + t] = ok[t] != 0;
      aheading[o + t] = ok[t] ? wrap(hd[t] - h) : 0.f;
      if (!ok[t]) ax[o + t] = ay[o + t] = avx[o + t] = avy[o + t] = 0.f;
    }
  }

  feature_row.clear();
  feature_kind.clear();
  feature_subtype.clear();
  point_offsets.assign(1, 0);
  px.clear();
  py.clear();
  if (!with_map || in.map_removed()) return;
  const auto kind = sh.column<uint8_t>(shard::kFeatureKind);
  const auto subtype = sh.column<uint8_t>(shard::kFeatureSubtype);
  const auto pt_off = sh.column<uint32_t>(shard::kFeaturePointOffsets);
  const float* gx = sh.column<float>(shard::kPointX).data();
  const float* gy = sh.column<float>(shard::kPointY).data();
  for (uint32_t ft = view.feature_begin; ft < view.feature_end; ++ft) {
    if (!in.keep_map_feature(slot, ft)) continue;
    const uint32_t p0 = pt_off[ft], p1 = pt_off[ft + 1];
    if (p0 == p1) continue;
    if (std::isfinite(radius)) {
      bool near = false;
      for (uint32_t p = p0; p < p1 && !near; ++p) {
        const float dx = gx[p] - f.x0, dy = gy[p] - f.y0;
        near = dx * dx + dy * dy <= r2;
      }
      if (!near) continue;
    }
    feature_row.push_back(ft);
    feature_kind.push_back(kind[ft]);
    feature_subtype.push_back(subtype[ft]);
    const std::size_t o = px.size();
    px.resize(o + (p1 - p0));
    py.resize(o + (p1 - p0));
    k.to_frame(gx + p0, gy + p0, &px[o], &py[o], p1 - p0, f);
    point_offsets.push_back(static_cast<uint32_t>(px.size()));
  }
}

}  // namespace trajrobust
