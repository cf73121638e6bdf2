// MotionCNN on the engine's own code (Eigen, fp32): batch-norm folded into the
// convolutions at load, convolutions as im2col + GEMM.
#include <Eigen/Core>

#include "src/models/model_loading.h"
#include "src/models/quant.h"
#include "trajrobust/error.h"
#include "trajrobust/predictor.h"
#include "trajrobust/rasterizer.h"

namespace trajrobust {

namespace {

using Mat = Eigen::MatrixXf;
using Vec = Eigen::VectorXf;
using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
constexpr float kBatchNormEps = 1e-5f;  // torch.nn.BatchNorm2d's default

// An activation: C x (H*W), element (c, y*W + x).
struct Act {
  Mat a;
  int h = 0, w = 0;
};

struct Conv {
  int in = 0, out = 0, k = 1, stride = 1, pad = 0;
  Mat w;  // [out, in*k*k], index (c*k + ky)*k + kx
  Vec b;
  Act apply(const Act& x) const {
    Act y;
    y.h = (x.h + 2 * pad - k) / stride + 1;
    y.w = (x.w + 2 * pad - k) / stride + 1;
    Mat col = Mat::Zero(static_cast<Eigen::Index>(in) * k * k, static_cast<Eigen::Index>(y.h) * y.w);
    for (int c = 0; c < in; ++c)
      for (int ky = 0; ky < k; ++ky)
        for (int kx = 0; kx < k; ++kx) {
          const Eigen::Index r = (static_cast<Eigen::Index>(c) * k + ky) * k + kx;
          for (int oy = 0; oy < y.h; ++oy) {
            const int iy = oy * stride - pad + ky;
            if (iy < 0 || iy >= x.h) continue;
            for (int ox = 0; ox < y.w; ++ox) {
              const int ix = ox * stride - pad + kx;
              if (ix >= 0 && ix < x.w) col(r, static_cast<Eigen::Index>(oy) * y.w + ox) = x.a(c, static_cast<Eigen::Index>(iy) * x.w + ix);
            }
          }
        }
    y.a = w * col;
    y.a.colwise() += b;
    return y;
  }
};

const float* data(const TensorFile& f, const std::string& name) { return f.tensors.at(name).f32_data(); }

// A bias-free convolution followed by batch norm, folded into one convolution.
Conv folded(const TensorFile& f, const std::string& conv, const std::string& bn, int in, int out, int k, int stride, int pad) {
  Conv c{in, out, k, stride, pad, Eigen::Map<const RowMajor>(data(f, conv + ".weight"), out, static_cast<Eigen::Index>(in) * k * k),
         Vec(out)};
  const float *g = data(f, bn + ".weight"), *beta = data(f, bn + ".bias"), *mean = data(f, bn + ".running_mean"),
              *var = data(f, bn + ".running_var");
  for (int o = 0; o < out; ++o) {
    const float s = g[o] / std::sqrt(var[o] + kBatchNormEps);
    c.w.row(o) *= s;
    c.b(o) = beta[o] - mean[o] * s;
  }
  return c;
}

void relu(Mat& m) { m = m.cwiseMax(0.f); }

struct Block {
  Conv c1, c2, sc;
  bool has_sc = false;
};

class EngineMotionCnn final : public Predictor {
 public:
  EngineMotionCnn(const TensorFile& f, const MotionCnnConfig& c, const std::string& where) : c_(c) {
    quant::check_weights(f, motioncnn_tensor_specs(c), where);
    stem_ = folded(f, "stem_conv", "stem_bn", 25, c.stem_channels, c.stem_kernel, c.stem_stride, 0);
    int in = c.stem_channels;
    for (std::size_t i = 0; i < c.stages.size(); ++i)
      for (int j = 0; j < c.stages[i].blocks; ++j) {
        const std::string p = "s" + std::to_string(i) + "b" + std::to_string(j) + ".";
        const int out = c.stages[i].channels, stride = j == 0 ? c.stages[i].stride : 1;
        Block b;
        b.c1 = folded(f, p + "c1", p + "b1", in, out, 3, stride, 1);
        b.c2 = folded(f, p + "c2", p + "b2", out, out, 3, 1, 1);
        b.has_sc = stride != 1 || in != out;
        if (b.has_sc) b.sc = folded(f, p + "sc", p + "bs", in, out, 1, stride, 0);
        blocks_.push_back(std::move(b));
        in = out;
      }
    const int outputs = c.head_outputs();
    head_w_ = Eigen::Map<const RowMajor>(data(f, "head.weight"), outputs, in);
    head_b_ = Eigen::Map<const Vec>(data(f, "head.bias"), outputs);
  }
  std::string_view name() const override { return "motioncnn"; }
  uint32_t uses() const override { return learned_model_uses("motioncnn"); }
  int modes() const override { return c_.modes; }

  // One raster -> positions [modes][80][2] (metres, agent frame) and softmax probabilities.
  void forward(const float* raster, float* pos, float* prob) const {
    Act x;
    x.h = x.w = raster::kSize;
    x.a = Eigen::Map<const RowMajor>(raster, 25, static_cast<Eigen::Index>(raster::kPixels));
    Act y = stem_.apply(x);
    relu(y.a);
    for (const Block& b : blocks_) {
      Act z = b.c1.apply(y);
      relu(z.a);
      z = b.c2.apply(z);
      z.a += b.has_sc ? b.sc.apply(y).a : y.a;
      relu(z.a);
      y = std::move(z);
    }
    const Vec pooled = y.a.rowwise().mean();
    const Vec out = head_w_ * pooled + head_b_;
    const int n = c_.modes * kFutureSteps * 2;
    for (int i = 0; i < n; ++i) pos[i] = out(i) * c_.output_scale;
    const Vec logits = out.tail(c_.modes);
    const float mx = logits.maxCoeff();
    const Vec e = (logits.array() - mx).exp();
    for (int m = 0; m < c_.modes; ++m) prob[m] = e(m) / e.sum();
  }

  void predict(const ModelInput& in, Prediction& out) const override {
    std::vector<float> raster(raster::kFloats), pos(static_cast<std::size_t>(c_.modes) * kFutureSteps * 2), prob(c_.modes);
    SceneContext ctx;
    for (int s = 0; s < in.batch->size(); ++s) {
      if (!in.observed(s)) continue;
      rasterize(in, s, c_.raster, ctx, raster.data());
      forward(raster.data(), pos.data(), prob.data());
      for (int m = 0; m < c_.modes; ++m) {
        for (int k = 0; k < kFutureSteps; ++k) {
          out.x[out.at(s, m) + k] = pos[(static_cast<std::size_t>(m) * kFutureSteps + k) * 2];
          out.y[out.at(s, m) + k] = pos[(static_cast<std::size_t>(m) * kFutureSteps + k) * 2 + 1];
        }
        out.prob[static_cast<std::size_t>(s) * c_.modes + m] = prob[m];
      }
    }
  }

 private:
  MotionCnnConfig c_;
  Conv stem_;
  std::vector<Block> blocks_;
  Mat head_w_;
  Vec head_b_;
};

void add_bn(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t n) {
  for (const char* k : {".weight", ".bias", ".running_mean", ".running_var"}) m[p + k] = {"F32", {n}};
}

}  // namespace

std::map<std::string, TensorSpec> motioncnn_tensor_specs(const MotionCnnConfig& c) {
  std::map<std::string, TensorSpec> m;
  m["stem_conv.weight"] = {"F32", {c.stem_channels, 25, c.stem_kernel, c.stem_kernel}};
  add_bn(m, "stem_bn", c.stem_channels);
  int64_t in = c.stem_channels;
  for (std::size_t i = 0; i < c.stages.size(); ++i)
    for (int j = 0; j < c.stages[i].blocks; ++j) {
      const std::string p = "s" + std::to_string(i) + "b" + std::to_string(j) + ".";
      const int64_t out = c.stages[i].channels;
      const int stride = j == 0 ? c.stages[i].stride : 1;
      m[p + "c1.weight"] = {"F32", {out, in, 3, 3}};
      add_bn(m, p + "b1", out);
      m[p + "c2.weight"] = {"F32", {out, out, 3, 3}};
      add_bn(m, p + "b2", out);
      if (stride != 1 || in != out) {
        m[p + "sc.weight"] = {"F32", {out, in, 1, 1}};
        add_bn(m, p + "bs", out);
      }
      in = out;
    }
  m["head.weight"] = {"F32", {c.head_outputs(), in}};
  m["head.bias"] = {"F32", {c.head_outputs()}};
  return m;
}

std::unique_ptr<Predictor> make_engine_motioncnn(const TensorFile& f, const std::string& where, const ModelOptions& options) {
  MotionCnnConfig c = MotionCnnConfig::from_json(weights_architecture(f, where));
  c.raster = options.raster.value_or(c.raster);
  return std::make_unique<EngineMotionCnn>(f, c, where);
}

}  // namespace trajrobust
