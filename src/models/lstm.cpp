// The LSTM encoder-decoder on the engine's own code (Eigen, fp32), from the
// same safetensors the torch model writes.
#include <Eigen/Core>

#include "src/models/model_loading.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

using Mat = Eigen::MatrixXf;
using Vec = Eigen::VectorXf;
using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct LstmLayer {
  Mat w_ih, w_hh;  // [4H, in], [4H, H]
  Vec bias;        // b_ih + b_hh
};

Mat matrix(const TensorFile& f, const std::string& name) {
  const Tensor& t = f.tensors.at(name);
  return Eigen::Map<const RowMajor>(t.f32_data(), t.shape[0], t.shape.size() > 1 ? t.shape[1] : 1);
}

std::vector<LstmLayer> load_lstm(const TensorFile& f, const std::string& prefix, int layers) {
  std::vector<LstmLayer> out;
  for (int l = 0; l < layers; ++l) {
    const std::string s = std::to_string(l);
    LstmLayer L;
    L.w_ih = matrix(f, prefix + ".weight_ih_l" + s);
    L.w_hh = matrix(f, prefix + ".weight_hh_l" + s);
    L.bias = matrix(f, prefix + ".bias_ih_l" + s) + matrix(f, prefix + ".bias_hh_l" + s);
    out.push_back(std::move(L));
  }
  return out;
}

// One step of a stacked LSTM over a batch (columns). PyTorch's gate order: i, f, g, o.
void lstm_step(const std::vector<LstmLayer>& layers, const Mat& input, std::vector<Mat>& h, std::vector<Mat>& c) {
  const Mat* x = &input;
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const auto& L = layers[l];
    const Eigen::Index H = L.w_hh.cols();
    Mat g = L.w_ih * *x + L.w_hh * h[l];
    g.colwise() += L.bias;
    auto sig = [](const auto& v) { return (1.0f + (-v.array()).exp()).inverse(); };
    const Mat i = sig(g.middleRows(0, H)), f = sig(g.middleRows(H, H)), o = sig(g.middleRows(3 * H, H));
    const Mat gg = g.middleRows(2 * H, H).array().tanh();
    c[l] = (f.array() * c[l].array() + i.array() * gg.array()).matrix();
    h[l] = (o.array() * c[l].array().tanh()).matrix();
    x = &h[l];
  }
}

class EngineLstm final : public Predictor {
 public:
  EngineLstm(const TensorFile& f, const LstmConfig& c, const std::string& where) : c_(c) {
    check_tensors(f, lstm_tensor_specs(c), where);
    enc_ = load_lstm(f, "encoder", c.layers);
    dec_ = load_lstm(f, "decoder", c.layers);
    head_w_ = matrix(f, "head.weight");
    head_b_ = matrix(f, "head.bias");
  }
  std::string_view name() const override { return "lstm"; }
  uint32_t uses() const override {
    return kInputTargetPast | kInputTargetCurrentPosition | kInputTargetVelocity | kInputTargetHeading;
  }
  int modes() const override { return 1; }

  void predict(const ModelInput& in, Prediction& out) const override {
    const int B = in.batch->size();
    if (B == 0) return;
    std::vector<float> feat(static_cast<std::size_t>(B) * kHistorySteps * kLstmFeatures);
    for (int s = 0; s < B; ++s) lstm_features(in, s, c_, &feat[static_cast<std::size_t>(s) * kHistorySteps * kLstmFeatures]);
    std::vector<Mat> h(c_.layers, Mat::Zero(c_.hidden, B)), cs(c_.layers, Mat::Zero(c_.hidden, B));
    Mat x(kLstmFeatures, B);
    for (int t = 0; t < kHistorySteps; ++t) {
      for (int s = 0; s < B; ++s)
        for (int k = 0; k < kLstmFeatures; ++k)
          x(k, s) = feat[(static_cast<std::size_t>(s) * kHistorySteps + t) * kLstmFeatures + k];
      lstm_step(enc_, x, h, cs);
    }
    Mat p(2, B);
    for (int s = 0; s < B; ++s) {
      float px = 0, py = 0;
      last_position(in, s, px, py);
      p(0, s) = px * c_.position_scale;
      p(1, s) = py * c_.position_scale;
    }
    const float inv = 1.0f / c_.position_scale;
    for (int k = 0; k < kFutureSteps; ++k) {
      lstm_step(dec_, p, h, cs);
      Mat delta = head_w_ * h.back();
      delta.colwise() += head_b_;
      p += delta;
      for (int s = 0; s < B; ++s) {
        out.x[out.at(s, 0) + k] = p(0, s) * inv;
        out.y[out.at(s, 0) + k] = p(1, s) * inv;
      }
    }
    for (int s = 0; s < B; ++s) out.prob[static_cast<std::size_t>(s)] = 1.f;
  }

 private:
  LstmConfig c_;
  std::vector<LstmLayer> enc_, dec_;
  Mat head_w_;
  Vec head_b_;
};

}  // namespace

std::map<std::string, TensorSpec> lstm_tensor_specs(const LstmConfig& c) {
  std::map<std::string, TensorSpec> m;
  const int64_t H = c.hidden;
  for (const char* part : {"encoder", "decoder"})
    for (int l = 0; l < c.layers; ++l) {
      const std::string p = std::string(part) + ".", s = std::to_string(l);
      const int64_t in = l > 0 ? H : (std::string(part) == "encoder" ? c.features : 2);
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
