// --backend torch: the same weights and features through libtorch, the
// reference the engine is checked and benchmarked against.
#include "src/models/model_loading.h"
#include "src/train/torch_models.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"

namespace trajrobust {

namespace {

class TorchLstm final : public Predictor {
 public:
  TorchLstm(const TensorFile& f, const std::string& where)
      : c_(LstmConfig::from_json(weights_architecture(f, where))), net_(c_) {
    torchm::load_tensors(*net_, f, where);
    net_->eval();
    // The sweep runs batches on its own threads; libtorch's intra-op threads on
    // top would oversubscribe the cores.
    torch::set_num_threads(1);
  }
  std::string_view name() const override { return "lstm"; }
  uint32_t uses() const override {
    return kInputTargetPast | kInputTargetCurrentPosition | kInputTargetVelocity | kInputTargetHeading;
  }
  int modes() const override { return 1; }
  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    torch::NoGradGuard guard;
    auto feat = torch::zeros({B, kHistorySteps, kLstmFeatures});
    auto start = torch::zeros({B, 2});
    for (int s = 0; s < B; ++s) {
      lstm_features(in, s, c_, feat[s].data_ptr<float>());
      float x = 0, y = 0;
      last_position(in, s, x, y);
      start[s][0] = x * c_.position_scale;
      start[s][1] = y * c_.position_scale;
    }
    const auto pos = net_->forward(feat, start).contiguous();
    const float* p = pos.data_ptr<float>();
    for (int s = 0; s < B; ++s) {
      for (int k = 0; k < kFutureSteps; ++k) {
        out.x[out.at(s, 0) + k] = p[(static_cast<std::size_t>(s) * kFutureSteps + k) * 2];
        out.y[out.at(s, 0) + k] = p[(static_cast<std::size_t>(s) * kFutureSteps + k) * 2 + 1];
      }
      out.prob[static_cast<std::size_t>(s)] = 1.f;
    }
  }

 private:
  LstmConfig c_;
  mutable torchm::LstmNet net_;
};

}  // namespace

std::unique_ptr<Predictor> make_torch_predictor(std::string_view name, const TensorFile& f, const std::string& where) {
  if (name == "lstm") return std::make_unique<TorchLstm>(f, where);
  fail(where, "no torch backend for model '" + std::string(name) + "'");
}

}  // namespace trajrobust
