// The model registry and the prediction buffers every model fills.
#include "trajrobust/error.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

std::unique_ptr<Predictor> make_constant_velocity();

Prediction::Prediction(int capacity, int m) : modes(m) {
  const auto n = static_cast<std::size_t>(capacity) * static_cast<std::size_t>(m);
  x.assign(n * kFutureSteps, 0.f);
  y.assign(n * kFutureSteps, 0.f);
  prob.assign(n, 0.f);
}

void Prediction::to_world(const ModelInput& in) {
  const auto& k = kernels::kernels();
  for (int s = 0; s < in.batch->size(); ++s) {
    if (!in.observed(s)) continue;
    for (int m = 0; m < modes; ++m) {
      const std::size_t o = at(s, m);
      k.from_frame(&x[o], &y[o], &x[o], &y[o], kFutureSteps, in.frame[s]);
    }
  }
}

std::vector<std::string> model_names() { return {"cv"}; }

std::unique_ptr<Predictor> make_predictor(std::string_view name) {
  if (name == "cv") return make_constant_velocity();
  std::string known;
  for (const auto& n : model_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("--models: unknown model '" + std::string(name) + "' (this build has " + known + ")");
}

}  // namespace trajrobust
