// --backend torch: the same weights and features through libtorch's own
// modules (nn::LSTM, nn::Linear, nn::Conv2d), the reference the engine is
// checked and benchmarked against. Training's hand-written passes on oneDNN's
// sgemm (LstmEncoderFn, LstmDecoderFn, LinearFn) are the project's code, not
// libtorch's, so the reference does not take them.
#include "src/models/model_loading.h"
#include "src/train/torch_models.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {

namespace {

class TorchLstm final : public Predictor {
 public:
  TorchLstm(const TensorFile& f, const std::string& where)
      : c_(LstmConfig::from_json(weights_architecture(f, where))), net_(c_) {
    torchm::load_tensors(*net_, f, where);
    net_->eval();
  }
  std::string_view name() const override { return "lstm"; }
  uint32_t uses() const override { return learned_model_uses("lstm"); }
  int modes() const override { return 1; }
  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    torch::NoGradGuard guard;
    const auto [feat, start] = net_->inputs(in);
    const auto pos = net_->forward_stepped(feat, start).contiguous();  // libtorch's LSTM, stepped over the future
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

class TorchMotionCnn final : public Predictor {
 public:
  TorchMotionCnn(const TensorFile& f, const std::string& where, const ModelOptions& options)
      : c_(MotionCnnConfig::from_json(weights_architecture(f, where))), net_(c_) {
    c_.raster = net_->config.raster = options.raster.value_or(c_.raster);
    torchm::load_tensors(*net_, f, where);
    net_->eval();
  }
  std::string_view name() const override { return "motioncnn"; }
  uint32_t uses() const override { return learned_model_uses("motioncnn"); }
  int modes() const override { return c_.modes; }
  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    torch::NoGradGuard guard;
    auto [pos, logits] = net_->forward(net_->images(in));
    pos = pos.contiguous();
    const auto prob = torch::softmax(logits, 1).contiguous();
    copy_modes(pos.data_ptr<float>(), prob.data_ptr<float>(), B, out);
  }

 private:
  MotionCnnConfig c_;
  mutable torchm::MotionCnnNet net_;
};

class TorchMultipath final : public Predictor {
 public:
  TorchMultipath(const TensorFile& f, std::string name, const std::string& where)
      : c_(MultipathConfig::from_json(weights_architecture(f, where))), net_(c_), name_(std::move(name)) {
    torchm::load_tensors(*net_, f, where);
    net_->libtorch_layers(true);
    net_->eval();
  }
  std::string_view name() const override { return name_; }
  uint32_t uses() const override { return learned_model_uses(name_); }
  int modes() const override { return c_.modes; }
  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    torch::NoGradGuard guard;
    const auto t = torchm::multipath_tensors(in, c_);
    auto [mean, log_sigma, rho, logits] = net_->forward(t.target, t.agents, t.agent_mask, t.segments, t.segment_mask);
    mean = mean.contiguous();
    const auto prob = torch::softmax(logits, 1).contiguous();
    copy_modes(mean.data_ptr<float>(), prob.data_ptr<float>(), B, out);
  }

 private:
  MultipathConfig c_;
  mutable torchm::MultipathNet net_;
  std::string name_;
};

}  // namespace

std::unique_ptr<Predictor> make_torch_predictor(std::string_view name, const TensorFile& f, const std::string& where,
                                                const ModelOptions& options) {
  if (name == "lstm") return std::make_unique<TorchLstm>(f, where);
  if (name == "motioncnn") return std::make_unique<TorchMotionCnn>(f, where, options);
  if (name == "multipath" || name == "multipath_ens") return std::make_unique<TorchMultipath>(f, std::string(name), where);
  fail(where, "no torch backend for model '" + std::string(name) + "'");
}

}  // namespace trajrobust
