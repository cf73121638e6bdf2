// Internal to src/models: the fp32 layers the engine's models are built from,
// loaded from safetensors tensors named as libtorch names them.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "trajrobust/safetensors.h"

namespace trajrobust::layers {

using Mat = Eigen::MatrixXf;  // column-major; batches and sets are columns
using Vec = Eigen::VectorXf;
using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// A tensor as a matrix ([rows, cols] row-major in the file; a vector is one column).
inline Mat matrix(const TensorFile& f, const std::string& name) {
  const Tensor& t = f.tensors.at(name);
  const Eigen::Index cols = t.shape.size() > 1 ? t.numel() / t.shape[0] : 1;
  return Eigen::Map<const RowMajor>(t.f32_data(), t.shape[0], cols);
}
inline Vec vector(const TensorFile& f, const std::string& name) { return matrix(f, name).col(0); }

inline Mat sigmoid(const Mat& x) { return (1.0f + (-x.array()).exp()).inverse().matrix(); }
inline Mat relu(const Mat& x) { return x.cwiseMax(0.f); }

struct Linear {
  Mat w;
  Vec b;
  Linear() = default;
  Linear(const TensorFile& f, const std::string& p) : w(matrix(f, p + ".weight")), b(vector(f, p + ".bias")) {}
  Mat operator()(const Mat& x) const {
    Mat y = w * x;
    y.colwise() += b;
    return y;
  }
};

// Linear -> ReLU -> Linear, as torchm::Mlp.
struct Mlp {
  Linear l1, l2;
  Mlp() = default;
  Mlp(const TensorFile& f, const std::string& p) : l1(f, p + ".l1"), l2(f, p + ".l2") {}
  Mat operator()(const Mat& x) const { return l2(relu(l1(x))); }
};

struct LstmLayer {
  Mat w_ih, w_hh;  // [4H, in], [4H, H]
  Vec bias;        // b_ih + b_hh
};

inline std::vector<LstmLayer> load_lstm(const TensorFile& f, const std::string& prefix, int layers) {
  std::vector<LstmLayer> out;
  for (int l = 0; l < layers; ++l) {
    const std::string s = std::to_string(l);
    out.push_back({matrix(f, prefix + ".weight_ih_l" + s), matrix(f, prefix + ".weight_hh_l" + s),
                   vector(f, prefix + ".bias_ih_l" + s) + vector(f, prefix + ".bias_hh_l" + s)});
  }
  return out;
}

// One step of a stacked LSTM over a batch (columns); PyTorch's gate order i, f, g, o.
inline void lstm_step(const std::vector<LstmLayer>& layers, const Mat& input, std::vector<Mat>& h, std::vector<Mat>& c) {
  const Mat* x = &input;
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const auto& L = layers[l];
    const Eigen::Index H = L.w_hh.cols();
    Mat g = L.w_ih * *x + L.w_hh * h[l];
    g.colwise() += L.bias;
    const Mat i = sigmoid(g.middleRows(0, H)), f = sigmoid(g.middleRows(H, H)), o = sigmoid(g.middleRows(3 * H, H));
    const Mat gg = g.middleRows(2 * H, H).array().tanh();
    c[l] = (f.array() * c[l].array() + i.array() * gg.array()).matrix();
    h[l] = (o.array() * c[l].array().tanh()).matrix();
    x = &h[l];
  }
}

}  // namespace trajrobust::layers
