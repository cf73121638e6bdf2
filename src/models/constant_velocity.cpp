// Constant velocity: x(t) = x0 + t v0 from the last observed position and
// velocity, for t = 0.1 ... 8.0 s after the current step.
#include "trajrobust/error.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

class ConstantVelocity final : public Predictor {
 public:
  std::string_view name() const override { return "cv"; }
  uint32_t uses() const override { return kInputTargetCurrentPosition | kInputTargetVelocity; }
  int modes() const override { return 1; }
  void predict(const ModelInput& in, Prediction& out) const override {
    const auto& k = kernels::kernels();
    for (int s = 0; s < in.batch->size(); ++s) {
      const int last = in.last_observed[s];
      if (last < 0) continue;
      const std::size_t h = in.at(s, last);
      // Steps after the current one, counted from the last observation (later than it if the current step is missing).
      const float t0 = static_cast<float>((kCurrentStep + 1 - last) * kStepSeconds);
      const std::size_t o = out.at(s, 0);
      k.cv_extrapolate(in.x[h], in.y[h], in.vx[h], in.vy[h], t0, static_cast<float>(kStepSeconds), &out.x[o], &out.y[o],
                       kFutureSteps);
      out.prob[static_cast<std::size_t>(s)] = 1.f;
    }
  }
};

}  // namespace

std::unique_ptr<Predictor> make_constant_velocity() { return std::make_unique<ConstantVelocity>(); }

}  // namespace trajrobust
