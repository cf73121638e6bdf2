// MotionCNN on the engine's own code. fp32: Eigen, batch-norm folded into the
// convolutions at load, convolutions as im2col + GEMM. int8 (from a quantised
// file): NHWC u8 activations end to end, convolutions as implicit GEMMs
// (kernels/conv_s8.h) with batch-norm folded into the per-channel scales at
// load and bias, residual, ReLU and requantisation fused into each epilogue.
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cstring>

#include "kernels/conv_s8.h"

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
  std::string point;  // the calibration point of its input (empty: observed elsewhere)
  std::string reads;  // the point whose code it reads in int8 (its MACs are counted there)
  Act apply(const Act& x) const {
    if (!point.empty()) quant::observe(point, x.a.data(), static_cast<std::size_t>(x.a.size()));
    Act y;
    y.h = (x.h + 2 * pad - k) / stride + 1;
    y.w = (x.w + 2 * pad - k) / stride + 1;
    if (!reads.empty()) quant::count_work(reads, static_cast<uint64_t>(w.size()) * static_cast<uint64_t>(y.h) * static_cast<uint64_t>(y.w));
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

// Batch norm as a per-channel affine map: y = s x + t.
struct BnFold {
  std::vector<float> s, t;
};
BnFold bn_fold(const TensorFile& f, const std::string& bn, int out) {
  const float *g = data(f, bn + ".weight"), *beta = data(f, bn + ".bias"), *mean = data(f, bn + ".running_mean"),
              *var = data(f, bn + ".running_var");
  BnFold b;
  for (int o = 0; o < out; ++o) {
    b.s.push_back(g[o] / std::sqrt(var[o] + kBatchNormEps));
    b.t.push_back(beta[o] - mean[o] * b.s.back());
  }
  return b;
}

// A bias-free convolution followed by batch norm, folded into one convolution.
Conv folded(const TensorFile& f, const std::string& conv, const std::string& bn, int in, int out, int k, int stride, int pad) {
  Conv c{in, out, k, stride, pad, Eigen::Map<const RowMajor>(data(f, conv + ".weight"), out, static_cast<Eigen::Index>(in) * k * k),
         Vec(out), {}};
  const BnFold b = bn_fold(f, bn, out);
  for (int o = 0; o < out; ++o) {
    c.w.row(o) *= b.s[static_cast<std::size_t>(o)];
    c.b(o) = b.t[static_cast<std::size_t>(o)];
  }
  return c;
}

// The calibration points (docs/quantization.md): each convolution's input,
// a projection shortcut's output, the last block's output and the pooled vector.
std::string block_prefix(std::size_t stage, int block) { return "s" + std::to_string(stage) + "b" + std::to_string(block) + "."; }
constexpr const char* kStemPoint = "stem_conv";
constexpr const char* kPoolPoint = "pool";
constexpr const char* kHeadPoint = "head";

void relu(Mat& m) { m = m.cwiseMax(0.f); }

// MotionCNN's shapes, in one place for both forwards and the MAC count: the
// stem's output side, then each residual block's channels, stride and output side.
int stem_side(const MotionCnnConfig& c) { return (raster::kSize - c.stem_kernel) / c.stem_stride + 1; }
struct BlockShape {
  std::string prefix;  // "s<stage>b<block>."
  int in = 0, out = 0, stride = 1, size = 0;
  bool shortcut = false;  // a projection shortcut: the stride or the channel count changes
};
std::vector<BlockShape> block_shapes(const MotionCnnConfig& c) {
  std::vector<BlockShape> shapes;
  int in = c.stem_channels, size = stem_side(c);
  for (std::size_t i = 0; i < c.stages.size(); ++i)
    for (int j = 0; j < c.stages[i].blocks; ++j) {
      BlockShape b;
      b.prefix = block_prefix(i, j);
      b.in = in;
      b.out = c.stages[i].channels;
      b.stride = j == 0 ? c.stages[i].stride : 1;
      size = (size + 2 - 3) / b.stride + 1;
      b.size = size;
      b.shortcut = b.stride != 1 || b.in != b.out;
      shapes.push_back(b);
      in = b.out;
    }
  return shapes;
}

struct Block {
  Conv c1, c2, sc;
  bool has_sc = false;
  std::string sc_out;  // the shortcut output's calibration point
};

// ---- int8 ----

// A quantised convolution with batch norm folded into its per-channel scales;
// NHWC weights reordered to [out][ky][kx][in] (planar: as stored).
kernels::ConvS8 load_conv(const TensorFile& f, const std::string& conv, const std::string& bn, int in, int out, int k, int stride,
                          int pad, quant::Range input, bool planar) {
  const quant::Weights q = quant::read_weights(f, conv + ".weight");
  const BnFold b = bn_fold(f, bn, out);
  kernels::ConvS8 cv;
  cv.in = in;
  cv.out = out;
  cv.k = k;
  cv.stride = stride;
  cv.pad = pad;
  cv.planar = planar;
  cv.in_zero = input.zero;
  const int kk = in * k * k;
  std::vector<int8_t> w(q.q.size());
  for (int o = 0; o < out; ++o)
    for (int c = 0; c < in; ++c)
      for (int t = 0; t < k * k; ++t) {
        const std::size_t from = static_cast<std::size_t>(o) * kk + static_cast<std::size_t>(c) * k * k + t;
        w[planar ? from : static_cast<std::size_t>(o) * kk + static_cast<std::size_t>(t) * in + c] = q.q[from];
      }
  cv.w = kernels::pack_s8(w.data(), out, kk);
  for (int o = 0; o < out; ++o) {
    cv.scale.push_back(input.scale * q.scale[static_cast<std::size_t>(o)] * b.s[static_cast<std::size_t>(o)]);
    cv.scale_lo.push_back(cv.scale.back() / static_cast<float>(kernels::kMaxActivation));
    cv.bias.push_back(b.t[static_cast<std::size_t>(o)]);
  }
  if (planar) kernels::set_skip_sums(cv);
  return cv;
}

kernels::ConvEpilogue requantise(quant::Range out, bool relu) {
  kernels::ConvEpilogue e;
  e.relu = relu;
  e.out_scale = out.scale;
  e.out_zero = out.zero;
  return e;
}

class Int8Net {
 public:
  Int8Net(const TensorFile& f, const MotionCnnConfig& c) : c_(c) {
    stem_in_ = quant::read_range(f, kStemPoint);
    {  // what an undrawn (0) raster pixel quantises to: the planes' fill outside the drawn rectangles
      const float nothing = 0.f;
      kernels::kernels().quantize_u8(&nothing, &raster_zero_code_, 1, 1.f / stem_in_.scale, stem_in_.zero);
    }
    const std::vector<BlockShape> shapes = block_shapes(c);
    std::vector<quant::Range> inputs;  // each block's input range; then the pool's
    for (const BlockShape& s : shapes) inputs.push_back(quant::read_range(f, s.prefix + "c1"));
    inputs.push_back(quant::read_range(f, kPoolPoint));
    stem_ = load_conv(f, "stem_conv", "stem_bn", raster::kChannels, c.stem_channels, c.stem_kernel, c.stem_stride, 0, stem_in_, true);
    stem_size_ = stem_side(c);
    for (std::size_t n = 0; n < shapes.size(); ++n) {
      const BlockShape& s = shapes[n];
      const std::string& p = s.prefix;
      QBlock b;
      b.in = inputs[n];
      b.mid = quant::read_range(f, p + "c2");
      b.out = inputs[n + 1];
      b.c1 = load_conv(f, p + "c1", p + "b1", s.in, s.out, 3, s.stride, 1, b.in, false);
      b.c2 = load_conv(f, p + "c2", p + "b2", s.out, s.out, 3, 1, 1, b.mid, false);
      b.has_sc = s.shortcut;
      if (b.has_sc) {
        b.sc_range = quant::read_range(f, p + "sc.out");
        b.sc = load_conv(f, p + "sc", p + "bs", s.in, s.out, 1, s.stride, 0, b.in, false);
      }
      b.size = s.size;
      for (const quant::Range& r : {b.in, b.mid, b.out})
        if (r.zero != 0) throw Error("int8 MotionCNN: a ReLU output's range must have zero point 0 (" + p + ")");
      blocks_.push_back(std::move(b));
    }
    head_ = quant::Dense(f, "head.weight", "head.bias", kHeadPoint, nullptr);
  }

  // One raster -> the head's outputs. Only the canvas's ink rectangles are
  // quantised: the planes hold the zero code everywhere else, as the canvas
  // holds 0 (the same bytes as quantising the whole raster). A canvas layer
  // the planes already hold (the same version: a layer kept from the last
  // raster) is not quantised again.
  void forward(const RasterCanvas& raster, Vec& out) const {
    struct Images {
      kernels::ImageU8 mid, sc, out;
    };
    struct Planes {
      AlignedVector<uint8_t> u8;
      std::array<uint64_t, RasterCanvas::kLayers> version{};                      // the canvas layer each holds the codes of
      std::array<std::vector<RasterInk::Rect>, RasterCanvas::kLayers> written;  // its rectangles
      float inv_scale = 0;
      int32_t zero = 0;
    };
    thread_local Planes planes;
    thread_local kernels::ImageU8 stem_out;
    thread_local std::vector<Images> images;
    const auto& kt = kernels::kernels();
    const float inv_scale = 1.f / stem_in_.scale;
    const uint8_t zero_code = raster_zero_code_;
    const std::size_t bytes = kernels::planar_bytes(raster::kChannels, raster::kSize, raster::kSize);
    if (planes.u8.size() != bytes || planes.inv_scale != inv_scale || planes.zero != stem_in_.zero) {  // a first use, or another model's range
      planes.u8.assign(bytes, 0);
      std::fill(planes.u8.begin(), planes.u8.begin() + static_cast<std::ptrdiff_t>(raster::kFloats), zero_code);
      planes.version.fill(0);
      for (auto& w : planes.written) w.clear();
      planes.inv_scale = inv_scale;
      planes.zero = stem_in_.zero;
    }
    for (std::size_t l = 0; l < RasterCanvas::kLayers; ++l) {
      const RasterCanvas::Layer& layer = raster.layers[l];
      if (planes.version[l] == layer.version) continue;
      for (const RasterInk::Rect& k : planes.written[l])
        kt.fill_rows_u8(planes.u8.data() + rect_offset(k.r, k.channel), raster::kSize, k.r.height(), k.r.width(), zero_code);
      for (const RasterInk::Rect& k : layer.ink.rects) {  // overlapping rectangles write the same bytes twice
        const std::size_t at = rect_offset(k.r, k.channel);
        kt.quantize_u8_rows(raster.data.data() + at, planes.u8.data() + at, raster::kSize, k.r.height(), k.r.width(), inv_scale,
                            stem_in_.zero);
      }
      planes.written[l] = layer.ink.rects;
      planes.version[l] = layer.version;
    }
    // The raster itself is one digit (coverage in 1/127 steps); every image
    // after it has the digits of the point that reads it.
    ensure(stem_out, stem_size_, stem_size_, c_.stem_channels, 1, blocks_.front().in.digits);
    // Rows outside a channel's rectangle hold the zero code: the stem skips them.
    kernels::conv_planar_u8s8(stem_, planes.u8.data(), raster::kSize, raster::kSize, requantise(blocks_.front().in, true), stem_out,
                              raster.ink.bounds.data(), zero_code);
    images.resize(blocks_.size());
    const kernels::ImageU8* x = &stem_out;
    for (std::size_t i = 0; i < blocks_.size(); ++i) {
      const QBlock& b = blocks_[i];
      Images& im = images[i];
      ensure(im.mid, b.size, b.size, b.c1.out, 1, b.mid.digits);
      ensure(im.out, b.size, b.size, b.c1.out, 1, b.out.digits);
      kernels::conv_u8s8(b.c1, *x, requantise(b.mid, true), im.mid);
      kernels::ConvEpilogue e = requantise(b.out, true);
      if (b.has_sc) {
        ensure(im.sc, b.size, b.size, b.c1.out, 0, b.sc_range.digits);
        kernels::conv_u8s8(b.sc, *x, requantise(b.sc_range, false), im.sc);
        e.residual = &im.sc;
        e.res_scale = b.sc_range.scale;
        e.res_zero = b.sc_range.zero;
      } else {
        e.residual = x;
        e.res_scale = b.in.scale;
        e.res_zero = b.in.zero;
      }
      kernels::conv_u8s8(b.c2, im.mid, e, im.out);
      x = &im.out;
    }
    // Global average pool of the last block's output, dequantised.
    const quant::Range pr = blocks_.back().out;
    const bool two = x->digits() == 2;
    Mat pooled = Mat::Zero(x->c, 1);
    for (int y = 0; y < x->h; ++y)
      for (int px = 0; px < x->w; ++px) {
        const uint8_t* v = x->at(y, px);
        const uint8_t* l = two ? x->lo.data() + (v - x->data.data()) : nullptr;
        for (int ch = 0; ch < x->c; ++ch)
          pooled(ch, 0) += pr.scale * static_cast<float>(v[ch] - pr.zero) +
                           (two ? pr.scale / static_cast<float>(kernels::kMaxActivation) * static_cast<float>(l[ch] - kernels::kLowZero) : 0.f);
      }
    pooled /= static_cast<float>(x->h * x->w);
    out = head_(pooled);
  }

 private:
  struct QBlock {
    kernels::ConvS8 c1, c2, sc;
    bool has_sc = false;
    int size = 0;  // output side
    quant::Range in, mid, out, sc_range;
  };
  // Images keep their zero border between forwards; only a new shape resets them.
  static void ensure(kernels::ImageU8& im, int h, int w, int c, int pad, int d) {
    if (im.h != h || im.w != w || im.c != c || im.pad != pad || im.data.empty() || im.digits() != d) im.reset(h, w, c, pad, 0, d);
  }
  MotionCnnConfig c_;
  kernels::ConvS8 stem_;
  quant::Range stem_in_;
  uint8_t raster_zero_code_ = 0;
  int stem_size_ = 0;
  std::vector<QBlock> blocks_;
  quant::Dense head_;
};

// One raster's multiply-accumulates: the stem, each block's two 3x3
// convolutions and its 1x1 shortcut where it has one, and the head; the shapes
// both forwards above build.
uint64_t motioncnn_macs(const MotionCnnConfig& c) {
  const auto side = static_cast<uint64_t>(stem_side(c));
  uint64_t macs = side * side * static_cast<uint64_t>(c.stem_channels) * raster::kChannels * c.stem_kernel * c.stem_kernel;
  auto in = static_cast<uint64_t>(c.stem_channels);
  for (const BlockShape& s : block_shapes(c)) {
    const auto size = static_cast<uint64_t>(s.size), out = static_cast<uint64_t>(s.out);
    macs += size * size * out * (9 * in + 9 * out + (s.shortcut ? in : 0));
    in = out;
  }
  return macs + in * static_cast<uint64_t>(c.head_outputs());
}

class EngineMotionCnn final : public Predictor {
 public:
  EngineMotionCnn(const TensorFile& f, const MotionCnnConfig& c, const std::string& where) : c_(c) {
    quant::check_weights(f, motioncnn_tensor_specs(c), where);
    if (quant::is_int8(f)) {
      try {
        int8_ = std::make_unique<Int8Net>(f, c);
      } catch (const Error& e) {
        fail(where, e.what());
      }
      return;
    }
    stem_ = folded(f, "stem_conv", "stem_bn", raster::kChannels, c.stem_channels, c.stem_kernel, c.stem_stride, 0);
    stem_.point = kStemPoint;  // no `reads`: the int8 stem reads the raster in one digit whatever the point's digits
    plan_.push_back({"stem_conv.weight", kStemPoint});
    for (const BlockShape& s : block_shapes(c)) {
      const std::string& p = s.prefix;
      Block b;
      b.c1 = folded(f, p + "c1", p + "b1", s.in, s.out, 3, s.stride, 1);
      b.c1.point = b.c1.reads = p + "c1";
      b.c2 = folded(f, p + "c2", p + "b2", s.out, s.out, 3, 1, 1);
      b.c2.point = b.c2.reads = p + "c2";
      plan_.push_back({p + "c1.weight", p + "c1"});
      plan_.push_back({p + "c2.weight", p + "c2"});
      b.has_sc = s.shortcut;
      if (b.has_sc) {
        b.sc = folded(f, p + "sc", p + "bs", s.in, s.out, 1, s.stride, 0);  // reads the block input: c1's point
        b.sc.reads = p + "c1";
        b.sc_out = p + "sc.out";
        plan_.push_back({p + "sc.weight", p + "c1"});
        plan_.push_back({"", b.sc_out});
      }
      blocks_.push_back(std::move(b));
    }
    plan_.push_back({"", kPoolPoint});
    head_ = quant::Dense(f, "head.weight", "head.bias", kHeadPoint, &plan_);
  }
  QuantPlan quant_plan() const override { return plan_; }
  uint64_t macs_per_target() const override { return motioncnn_macs(c_); }
  std::string_view name() const override { return "motioncnn"; }
  uint32_t uses() const override { return learned_model_uses("motioncnn"); }
  int modes() const override { return c_.modes; }

  // One raster -> positions [modes][80][2] (metres, agent frame) and softmax probabilities.
  void forward(const RasterCanvas& raster, float* pos, float* prob) const {
    Vec out;
    if (int8_) int8_->forward(raster, out);
    else forward_fp32(raster.data.data(), out);
    const int n = c_.modes * kFutureSteps * 2;
    for (int i = 0; i < n; ++i) pos[i] = out(i) * c_.output_scale;
    const Vec logits = out.tail(c_.modes);
    const float mx = logits.maxCoeff();
    const Vec e = (logits.array() - mx).exp();
    for (int m = 0; m < c_.modes; ++m) prob[m] = e(m) / e.sum();
  }

  void forward_fp32(const float* raster, Vec& out) const {
    Act x;
    x.h = x.w = raster::kSize;
    x.a = Eigen::Map<const RowMajor>(raster, raster::kChannels, static_cast<Eigen::Index>(raster::kPixels));
    Act y = stem_.apply(x);
    relu(y.a);
    for (const Block& b : blocks_) {
      Act z = b.c1.apply(y);
      relu(z.a);
      z = b.c2.apply(z);
      if (b.has_sc) {
        const Act s = b.sc.apply(y);
        quant::observe(b.sc_out, s.a.data(), static_cast<std::size_t>(s.a.size()));
        z.a += s.a;
      } else {
        z.a += y.a;
      }
      relu(z.a);
      y = std::move(z);
    }
    quant::observe(kPoolPoint, y.a.data(), static_cast<std::size_t>(y.a.size()));
    const Vec pooled = y.a.rowwise().mean();
    out = head_(pooled);
  }

  void predict(const ModelInput& in, Prediction& out) const override {
    const ModelInput* inputs[] = {&in};
    Prediction* outs[] = {&out};
    predict_each(inputs, outs);
  }

  // Target by target, each target's rasters under every input one after
  // another in one canvas, so the layers they share are drawn once.
  void predict_each(std::span<const ModelInput* const> inputs, std::span<Prediction* const> outs) const override {
    std::vector<float> pos(static_cast<std::size_t>(c_.modes) * kFutureSteps * 2), prob(c_.modes);
    thread_local RasterCanvas raster;  // kept between calls: each raster redraws only what differs from the last
    thread_local SceneContext ctx;
    if (inputs.empty()) return;
    const int n = inputs.front()->batch->size();
    for (const ModelInput* in : inputs)
      if (in->batch->size() != n) throw Error("internal: MotionCNN's predict_each with inputs of different batch sizes");
    for (int s = 0; s < n; ++s)
      rasterize_each(inputs, s, c_.raster, ctx, raster, [&](std::size_t k) {
        forward(raster, pos.data(), prob.data());
        Prediction& out = *outs[k];
        for (int m = 0; m < c_.modes; ++m) {
          for (int t = 0; t < kFutureSteps; ++t) {
            out.x[out.at(s, m) + t] = pos[(static_cast<std::size_t>(m) * kFutureSteps + t) * 2];
            out.y[out.at(s, m) + t] = pos[(static_cast<std::size_t>(m) * kFutureSteps + t) * 2 + 1];
          }
          out.prob[static_cast<std::size_t>(s) * c_.modes + m] = prob[m];
        }
      });
  }

 private:
  MotionCnnConfig c_;
  QuantPlan plan_;
  Conv stem_;
  std::vector<Block> blocks_;
  quant::Dense head_;
  std::unique_ptr<Int8Net> int8_;
};

void add_bn(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t n) {
  for (const char* k : {".weight", ".bias", ".running_mean", ".running_var"}) m[p + k] = {"F32", {n}};
}

}  // namespace

std::map<std::string, TensorSpec> motioncnn_tensor_specs(const MotionCnnConfig& c) {
  std::map<std::string, TensorSpec> m;
  m["stem_conv.weight"] = {"F32", {c.stem_channels, raster::kChannels, c.stem_kernel, c.stem_kernel}};
  add_bn(m, "stem_bn", c.stem_channels);
  int64_t in = c.stem_channels;
  for (const BlockShape& s : block_shapes(c)) {
    const std::string& p = s.prefix;
    const int64_t out = s.out;
    m[p + "c1.weight"] = {"F32", {out, in, 3, 3}};
    add_bn(m, p + "b1", out);
    m[p + "c2.weight"] = {"F32", {out, out, 3, 3}};
    add_bn(m, p + "b2", out);
    if (s.shortcut) {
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
