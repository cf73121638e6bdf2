// The LSTM encoder-decoder on the engine's own code, from the same
// safetensors the torch model writes: fp32 (Eigen) or, from a quantised file,
// int8 gate products (the recurrent and inter-layer matrices; the raw-feature
// input matrices stay fp32) with the vectorised cell.
#include "src/models/eigen_layers.h"

#include "src/models/model_loading.h"
#include "src/models/quant.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

using layers::lstm_step;
using layers::LstmLayer;
using layers::Mat;
using layers::matrix;
using layers::Vec;

class EngineLstm final : public Predictor {
 public:
  EngineLstm(const TensorFile& f, const LstmConfig& c, const std::string& where) : c_(c) {
    quant::check_weights(f, lstm_tensor_specs(c), where);
    enc_ = layers::load_lstm(f, "encoder", c.layers, &plan_);
    dec_ = layers::load_lstm(f, "decoder", c.layers, &plan_);
    head_ = layers::Linear(f, "head", &plan_, true);  // fp32: its output is summed over the 80 decoder steps
  }
  QuantPlan quant_plan() const override { return plan_; }
  uint64_t macs_per_target() const override {
    // Each weight matrix once a step: the encoder's over the history, the
    // decoder's and the head's over the future.
    uint64_t macs = 0;
    for (const auto& [name, spec] : lstm_tensor_specs(c_)) {
      if (spec.shape.size() != 2) continue;  // biases
      const uint64_t steps = name.rfind("encoder.", 0) == 0 ? kHistorySteps : kFutureSteps;
      macs += steps * static_cast<uint64_t>(spec.shape[0] * spec.shape[1]);
    }
    return macs;
  }
  std::string_view name() const override { return "lstm"; }
  uint32_t uses() const override { return learned_model_uses("lstm"); }
  int modes() const override { return 1; }

  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    const int F = c_.num_features();
    std::vector<float> feat(static_cast<std::size_t>(B) * kHistorySteps * F);
    for (int s = 0; s < B; ++s) lstm_features(in, s, c_, &feat[static_cast<std::size_t>(s) * kHistorySteps * F]);
    // Eigen computes a product's last columns, past a multiple of its register
    // block, in another order than the others, so a track's forecast would
    // depend on how many tracks share its batch (and a distributed sweep's bytes
    // on the ranks). On a multiple of kColumnBlock columns, the extra ones zero,
    // every track gets the same arithmetic wherever it sits.
    constexpr int kColumnBlock = 8;
    const int N = (B + kColumnBlock - 1) / kColumnBlock * kColumnBlock;
    std::vector<Mat> h(c_.layers, Mat::Zero(c_.hidden, N)), cs(c_.layers, Mat::Zero(c_.hidden, N));
    Mat x = Mat::Zero(F, N);
    for (int t = 0; t < kHistorySteps; ++t) {
      for (int s = 0; s < B; ++s)
        for (int k = 0; k < F; ++k) x(k, s) = feat[(static_cast<std::size_t>(s) * kHistorySteps + t) * F + k];
      lstm_step(enc_, x, h, cs);
    }
    Mat p = Mat::Zero(2, N);
    for (int s = 0; s < B; ++s) {
      float px = 0, py = 0;
      last_position(in, s, px, py);
      p(0, s) = px * c_.position_scale;
      p(1, s) = py * c_.position_scale;
    }
    const float inv = 1.0f / c_.position_scale;
    for (int k = 0; k < kFutureSteps; ++k) {
      lstm_step(dec_, p, h, cs);
      p += head_(h.back());
      for (int s = 0; s < B; ++s) {
        out.x[out.at(s, 0) + k] = p(0, s) * inv;
        out.y[out.at(s, 0) + k] = p(1, s) * inv;
      }
    }
    for (int s = 0; s < B; ++s) out.prob[static_cast<std::size_t>(s)] = 1.f;
  }

 private:
  LstmConfig c_;
  QuantPlan plan_;
  std::vector<LstmLayer> enc_, dec_;
  layers::Linear head_;
};

}  // namespace

std::map<std::string, TensorSpec> lstm_tensor_specs(const LstmConfig& c) {
  std::map<std::string, TensorSpec> m;
  const int64_t H = c.hidden;
  for (const char* part : {"encoder", "decoder"})
    for (int l = 0; l < c.layers; ++l) {
      const std::string p = std::string(part) + ".", s = std::to_string(l);
      const int64_t in = l > 0 ? H : (std::string(part) == "encoder" ? c.num_features() : 2);
      m[p + "weight_ih_l" + s] = {"F32", {4 * H, in}};
      m[p + "weight_hh_l" + s] = {"F32", {4 * H, H}};
      m[p + "bias_ih_l" + s] = {"F32", {4 * H}};
      m[p + "bias_hh_l" + s] = {"F32", {4 * H}};
    }
  m["head.weight"] = {"F32", {2, H}};
  m["head.bias"] = {"F32", {2}};
  return m;
}

std::unique_ptr<Predictor> make_engine_lstm(const TensorFile& f, const std::string& where) {
  return std::make_unique<EngineLstm>(f, LstmConfig::from_json(weights_architecture(f, where)), where);
}

}  // namespace trajrobust
