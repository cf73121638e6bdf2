#include "trajrobust/features.h"

#include <algorithm>

namespace trajrobust {

void lstm_features(const ModelInput& in, int slot, const LstmConfig& c, float* out) {
  std::fill_n(out, kHistorySteps * kLstmFeatures, 0.f);
  const AgentBatch& b = *in.batch;
  const int type = std::min<int>(b.type[static_cast<std::size_t>(slot)], kAgentTypeCount - 1);
  for (int t = 0; t < kHistorySteps; ++t) {
    float* f = out + t * kLstmFeatures;
    f[8 + type] = 1.f;
    const std::size_t i = in.at(slot, t);
    if (!in.valid[i]) continue;
    f[0] = in.x[i] * c.position_scale;
    f[1] = in.y[i] * c.position_scale;
    f[2] = in.heading[i];
    f[3] = in.vx[i] * c.velocity_scale;
    f[4] = in.vy[i] * c.velocity_scale;
    f[5] = b.width[static_cast<std::size_t>(slot)] * c.size_scale;
    f[6] = b.length[static_cast<std::size_t>(slot)] * c.size_scale;
    f[7] = 1.f;
  }
}

void last_position(const ModelInput& in, int slot, float& x, float& y) {
  const int last = in.last_observed[static_cast<std::size_t>(slot)];
  x = last >= 0 ? in.x[in.at(slot, last)] : 0.f;
  y = last >= 0 ? in.y[in.at(slot, last)] : 0.f;
}

void future_in_frame(const ModelInput& in, int slot, float* x, float* y, float* valid) {
  const AgentBatch& b = *in.batch;
  const std::size_t g = b.at(slot, kHistorySteps);
  kernels::kernels().to_frame(&b.x[g], &b.y[g], x, y, kFutureSteps, in.frame[static_cast<std::size_t>(slot)]);
  for (int k = 0; k < kFutureSteps; ++k) valid[k] = b.valid[g + k] ? 1.f : 0.f;
}

}  // namespace trajrobust
