// Internal to src/models: the fp32 layers the engine's models are built from,
// loaded from safetensors tensors named as libtorch names them.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "src/models/quant.h"
#include "trajrobust/aligned.h"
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

// y = W x + b; int8 when its file says so (quant::Dense). `raw`: the input is
// raw features, which stay fp32.
struct Linear {
  quant::Dense d;
  Linear() = default;
  Linear(const TensorFile& f, const std::string& p, QuantPlan* plan, bool raw = false)
      : d(f, p + ".weight", p + ".bias", raw ? std::string() : p, plan) {}
  Mat operator()(const Mat& x, bool relu = false) const { return d(x, relu); }
};

// Linear -> ReLU -> Linear, as torchm::Mlp. In int8 the hidden layer stays
// u8: the first GEMM's epilogue applies ReLU and requantises into the second's range.
struct Mlp {
  Linear l1, l2;
  Mlp() = default;
  Mlp(const TensorFile& f, const std::string& p, QuantPlan* plan) : l1(f, p + ".l1", plan), l2(f, p + ".l2", plan) {}
  Mat operator()(const Mat& x) const {
    if (!(l1.d.int8() && l2.d.int8())) return l2(l1(x, true));
    thread_local AlignedVector<uint8_t> hidden, hidden_lo;
    const int rows = static_cast<int>(x.cols());
    const std::size_t stride = static_cast<std::size_t>((l2.d.inputs() + 3) / 4 * 4);
    hidden.assign(stride * static_cast<std::size_t>(rows), 0);
    hidden_lo.assign(hidden.size(), 0);
    kernels::GemmOut h;
    l2.d.requantise_into(h, hidden.data(), hidden_lo.data());
    h.map = kernels::RowMap::dense(stride);
    h.relu = true;
    l1.d.gemm(l1.d.quantized_input(x), h);
    kernels::GemmA a2{hidden.data(), stride, rows};
    if (l2.d.digits() == 2) a2.lo = hidden_lo.data();
    Mat y(l2.d.outputs(), rows);
    kernels::GemmOut o;
    o.kind = kernels::GemmOut::kF32;
    o.data = y.data();
    o.map = kernels::RowMap::dense(static_cast<std::size_t>(l2.d.outputs()));
    l2.d.gemm(a2, o);
    return y;
  }
};

struct LstmLayer {
  quant::Dense ih, hh;  // [4H, in], [4H, H]: fp32 (int8 files: ih only, for a raw input)
  Vec bias;             // b_ih + b_hh
  quant::Dense gates;   // int8: [W_ih | W_hh] over [x; h] (W_hh over h for a raw input), bias fused
  bool int8 = false, raw = false;
  int hidden = 0;
};

// `raw_input`: layer 0's input is raw features (kept fp32). Every hidden state
// of a stack shares one calibration point (`<prefix>.h`: o tanh(c) lies in
// (-1, 1) at every layer), and each layer's two matrices one scale group, so
// the int8 layer is a single GEMM over [x; h].
inline std::vector<LstmLayer> load_lstm(const TensorFile& f, const std::string& prefix, int layers, QuantPlan* plan,
                                        bool raw_input = true) {
  std::vector<LstmLayer> out;
  const std::string point = prefix + ".h";
  for (int l = 0; l < layers; ++l) {
    const std::string s = std::to_string(l), ih = prefix + ".weight_ih_l" + s, hh = prefix + ".weight_hh_l" + s;
    const std::string group = prefix + ".l" + s;
    LstmLayer L;
    L.raw = l == 0 && raw_input;
    L.bias = vector(f, prefix + ".bias_ih_l" + s) + vector(f, prefix + ".bias_hh_l" + s);
    L.int8 = f.tensors.at(hh).dtype == "I8";
    L.hidden = static_cast<int>(f.tensors.at(hh).shape.at(1));
    if (L.int8) {
      if (L.raw) L.ih = quant::Dense(f, ih, "", "", nullptr);
      L.gates = L.raw ? quant::Dense::joint(f, {hh}, L.bias, point) : quant::Dense::joint(f, {ih, hh}, L.bias, point);
    } else {
      L.ih = quant::Dense(f, ih, "", L.raw ? std::string() : point, plan, quant::kActivationDigits, group);
      L.hh = quant::Dense(f, hh, "", point, plan, quant::kActivationDigits, group);
    }
    out.push_back(std::move(L));
  }
  return out;
}

// One step of a stacked LSTM over a batch (columns); PyTorch's gate order i, f, g, o.
// fp32: Eigen's own exp; int8: one GEMM per layer and the lstm_cell kernel.
inline void lstm_step(const std::vector<LstmLayer>& layers, const Mat& input, std::vector<Mat>& h, std::vector<Mat>& c) {
  const Mat* x = &input;
  thread_local Mat g, h_new, xh;
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const auto& L = layers[l];
    const Eigen::Index H = L.hidden;
    if (L.int8) {
      if (L.raw) {
        L.ih.apply(*x, g);  // fp32, raw features
        L.gates.apply(h[l], g, false, true);
      } else {
        xh.resize(x->rows() + H, x->cols());
        xh.topRows(x->rows()) = *x;
        xh.bottomRows(H) = h[l];
        L.gates.apply(xh, g);
      }
      h_new.resize(H, g.cols());
      kernels::kernels().lstm_cell(g.data(), c[l].data(), h_new.data(), static_cast<int>(H), static_cast<int>(g.cols()));
      h[l].swap(h_new);
    } else {
      L.hh.apply(h[l], g);
      L.ih.apply(*x, g, false, true);
      g.colwise() += L.bias;
      const Mat i = sigmoid(g.middleRows(0, H)), f = sigmoid(g.middleRows(H, H)), o = sigmoid(g.middleRows(3 * H, H));
      const Mat gg = g.middleRows(2 * H, H).array().tanh();
      c[l] = (f.array() * c[l].array() + i.array() * gg.array()).matrix();
      h[l] = (o.array() * c[l].array().tanh()).matrix();
    }
    x = &h[l];
  }
}

}  // namespace trajrobust::layers
