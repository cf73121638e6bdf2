// Int8 inference: the implicit-GEMM convolutions against a direct
// convolution, the Dense layer and the fused MLP against fp32, the two-digit
// quantiser, range choice, and whole models against their fp32 versions.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstring>
#include <random>

#include "datasets/synthetic/generator.h"
#include "kernels/conv_s8.h"
#include "tests/test_util.h"
#include "trajrobust/batch.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"
#include "trajrobust/quantize.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/error.h"
#include <filesystem>
#include <nlohmann/json.hpp>
#include "src/models/eigen_layers.h"
#include "src/models/quant.h"

namespace trajrobust {
namespace {

using kernels::ConvEpilogue;
using kernels::ConvS8;
using kernels::ImageU8;

// The requantised output may differ from a double-precision reference by one
// code where the float epilogue rounds a value that sits on a half step.
constexpr int kRequantTolerance = 1;

struct RandomConv {
  ConvS8 conv;
  std::vector<int8_t> w;  // [out][ky][kx][in] (planar: [out][in][ky][kx])
};

RandomConv random_conv(std::mt19937& rng, int in, int out, int k, int stride, int pad, bool planar, int32_t in_zero) {
  RandomConv r;
  r.conv.in = in;
  r.conv.out = out;
  r.conv.k = k;
  r.conv.stride = stride;
  r.conv.pad = pad;
  r.conv.planar = planar;
  r.conv.in_zero = in_zero;
  r.w.resize(static_cast<std::size_t>(out) * in * k * k);
  for (auto& v : r.w) v = static_cast<int8_t>(static_cast<int>(rng() % 255) - 127);
  r.conv.w = kernels::pack_s8(r.w.data(), out, in * k * k);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (int o = 0; o < out; ++o) {
    r.conv.scale.push_back(2e-4f * (1.5f + u(rng)));
    r.conv.bias.push_back(u(rng));
  }
  return r;
}

int requant(double v, const ConvEpilogue& e) {
  if (e.relu) v = std::max(v, 0.0);
  return std::clamp(static_cast<int>(std::nearbyint(v / e.out_scale)) + e.out_zero, 0, kernels::kMaxActivation);
}

TEST(Int8Conv, ImplicitGemmMatchesDirectConvolution) {
  std::mt19937 rng(41);
  struct Case {
    int h, w, in, out, k, stride, pad;
    bool residual;
  };
  // MotionCNN's shapes (3x3 stride 1 and 2, 1x1 stride 2) at small sizes, ragged widths.
  for (const Case& c : {Case{9, 9, 16, 16, 3, 1, 1, true}, Case{14, 13, 16, 32, 3, 2, 1, false}, Case{14, 14, 16, 32, 1, 2, 0, false},
                        Case{7, 7, 64, 96, 3, 2, 1, false}, Case{5, 11, 32, 32, 3, 1, 1, true}, Case{3, 3, 96, 96, 3, 1, 1, true}}) {
    const int32_t zero = 3;
    RandomConv rc = random_conv(rng, c.in, c.out, c.k, c.stride, c.pad, false, zero);
    ImageU8 x;
    x.reset(c.h, c.w, c.in, 1, static_cast<uint8_t>(zero));
    for (int y = 0; y < c.h; ++y)
      for (int px = 0; px < c.w; ++px)
        for (int q = 0; q < c.in; ++q) x.at(y, px)[q] = static_cast<uint8_t>(rng() % 128);
    const int oh = (c.h + 2 * c.pad - c.k) / c.stride + 1, ow = (c.w + 2 * c.pad - c.k) / c.stride + 1;
    ImageU8 res;
    ConvEpilogue e;
    e.relu = c.residual;
    e.out_scale = 1.f / 9.f;
    e.out_zero = c.residual ? 0 : 60;
    if (c.residual) {
      res.reset(oh, ow, c.out, 1, 0);
      for (int y = 0; y < oh; ++y)
        for (int px = 0; px < ow; ++px)
          for (int q = 0; q < c.out; ++q) res.at(y, px)[q] = static_cast<uint8_t>(rng() % 128);
      e.residual = &res;
      e.res_scale = 0.05f;
      e.res_zero = 7;
    }
    ImageU8 out;
    out.reset(oh, ow, c.out, 1, 0);
    kernels::conv_u8s8(rc.conv, x, e, out);
    int worst = 0;
    for (int oy = 0; oy < oh; ++oy)
      for (int ox = 0; ox < ow; ++ox)
        for (int o = 0; o < c.out; ++o) {
          int64_t acc = 0;
          for (int ky = 0; ky < c.k; ++ky)
            for (int kx = 0; kx < c.k; ++kx) {
              const int iy = oy * c.stride - c.pad + ky, ix = ox * c.stride - c.pad + kx;
              for (int q = 0; q < c.in; ++q) {
                // Outside the image the border holds the zero point: it contributes nothing.
                const int a = (iy < 0 || iy >= c.h || ix < 0 || ix >= c.w) ? zero : x.at(iy, ix)[q];
                acc += static_cast<int64_t>(a - zero) * rc.w[((static_cast<std::size_t>(o) * c.k + ky) * c.k + kx) * c.in + q];
              }
            }
          double v = static_cast<double>(rc.conv.scale[o]) * static_cast<double>(acc) + rc.conv.bias[o];
          if (c.residual) v += e.res_scale * (res.at(oy, ox)[o] - e.res_zero);
          const int want = requant(v, e), got = out.at(oy, ox)[o];
          worst = std::max(worst, std::abs(want - got));
        }
    EXPECT_LE(worst, kRequantTolerance) << c.h << "x" << c.w << " " << c.in << "->" << c.out << " k" << c.k << " s" << c.stride;
    // The output's border stays at zero for the next convolution.
    EXPECT_EQ(out.at(-1, -1)[0], 0);
    EXPECT_EQ(out.at(oh, ow - 1)[c.out - 1], 0);
  }
}

// Two digits through a convolution (what the models run): a stride-1 and a
// stride-2 convolution and a two-digit residual, against the same arithmetic
// in double on the reconstructed values. At 64 and 96 channels the AVX-512
// tiles are three rows, so rows come in groups of the output's width (7 and
// 14, not multiples of 3), without the padded grid's columns.
TEST(Int8Conv, TwoDigitImagesThroughStride1And2) {
  std::mt19937 rng(67);
  for (const std::array<int, 4> shape : {std::array<int, 4>{10, 9, 16, 32}, {14, 14, 64, 64}, {7, 7, 96, 96}, {14, 13, 64, 96}})
  for (int stride : {1, 2}) {
    const int h = shape[0], w = shape[1], in = shape[2], out_c = shape[3];
    RandomConv rc = random_conv(rng, in, out_c, 3, stride, 1, false, 0);
    for (float s : rc.conv.scale) rc.conv.scale_lo.push_back(s / 127.f);
    ImageU8 x;
    x.reset(h, w, in, 1, 0, 2);
    for (int y = 0; y < h; ++y)
      for (int px = 0; px < w; ++px)
        for (int q = 0; q < in; ++q) {
          x.at(y, px)[q] = static_cast<uint8_t>(rng() % 128);
          x.lo[static_cast<std::size_t>(x.at(y, px) + q - x.data.data())] = static_cast<uint8_t>(rng() % 128);
        }
    const int oh = (h + 2 - 3) / stride + 1, ow = (w + 2 - 3) / stride + 1;
    ImageU8 res, out;
    res.reset(oh, ow, out_c, 1, 0, 2);
    for (std::size_t i = 0; i < res.data.size(); ++i) res.data[i] = static_cast<uint8_t>(rng() % 128), res.lo[i] = static_cast<uint8_t>(rng() % 128);
    out.reset(oh, ow, out_c, 1, 0, 2);
    ConvEpilogue e;
    e.relu = true;
    e.residual = &res;
    e.res_scale = 0.02f;
    e.out_scale = 4.f;  // wide enough that nothing saturates
    kernels::conv_u8s8(rc.conv, x, e, out);
    const auto value = [](const ImageU8& im, int y, int px, int q, float s, int z) {
      const std::size_t at = static_cast<std::size_t>(im.at(y, px) + q - im.data.data());
      return s * (im.data[at] - z) + s / 127.f * (im.lo[at] - 64);
    };
    double worst = 0;
    for (int oy = 0; oy < oh; ++oy)
      for (int ox = 0; ox < ow; ++ox)
        for (int o = 0; o < out_c; ++o) {
          double acc = 0;  // in units of the input scale (1: the digits' own scale)
          for (int ky = 0; ky < 3; ++ky)
            for (int kx = 0; kx < 3; ++kx) {
              const int iy = oy * stride - 1 + ky, ix = ox * stride - 1 + kx;
              if (iy < 0 || iy >= h || ix < 0 || ix >= w) continue;
              for (int q = 0; q < in; ++q)
                acc += value(x, iy, ix, q, 1.f, 0) * rc.w[((static_cast<std::size_t>(o) * 3 + ky) * 3 + kx) * in + q];
            }
          double v = rc.conv.scale[o] * acc + rc.conv.bias[o] + value(res, oy, ox, o, e.res_scale, 0);
          v = std::max(v, 0.0);
          worst = std::max(worst, std::abs(v - value(out, oy, ox, o, e.out_scale, 0)));
        }
    // Two digits: within a low step (scale / 127) of the exact value, plus float rounding.
    EXPECT_LT(worst, 1.01 * 4.0 / 127 / 2) << h << "x" << w << " " << in << "->" << out_c << " stride " << stride;
    EXPECT_EQ(out.lo[0], kernels::kLowZero) << "the low digit's border holds its zero point";
  }
}

TEST(Int8Conv, PlanarPatchifyMatchesDirect) {
  std::mt19937 rng(43);
  const int C = 5, H = 24, W = 20, K = 4, out_c = 16;
  RandomConv rc = random_conv(rng, C, out_c, K, K, 0, true, 0);
  std::vector<uint8_t> planes(kernels::planar_bytes(C, H, W), 0);
  for (std::size_t i = 0; i < static_cast<std::size_t>(C) * H * W; ++i) planes[i] = static_cast<uint8_t>(rng() % 128);
  ImageU8 out;
  const int oh = H / K, ow = W / K;
  out.reset(oh, ow, out_c, 1, 0);
  ConvEpilogue e;
  e.relu = true;
  e.out_scale = 0.2f;
  kernels::conv_planar_u8s8(rc.conv, planes.data(), H, W, e, out);
  int worst = 0;
  for (int oy = 0; oy < oh; ++oy)
    for (int ox = 0; ox < ow; ++ox)
      for (int o = 0; o < out_c; ++o) {
        int64_t acc = 0;
        for (int c = 0; c < C; ++c)
          for (int ky = 0; ky < K; ++ky)
            for (int kx = 0; kx < K; ++kx)
              acc += planes[(static_cast<std::size_t>(c) * H + oy * K + ky) * W + ox * K + kx] *
                     rc.w[((static_cast<std::size_t>(o) * C + c) * K + ky) * K + kx];
        const double v = static_cast<double>(rc.conv.scale[o]) * static_cast<double>(acc) + rc.conv.bias[o];
        worst = std::max(worst, std::abs(requant(v, e) - out.at(oy, ox)[o]));
      }
  EXPECT_LE(worst, kRequantTolerance);
}

// A sparse planar input (MotionCNN's raster: each channel holds the zero code
// outside its rectangle): skipping the rows outside the rectangles gives the
// same bytes as reading every row, for one- and two-digit outputs, empty
// rectangles, a whole one, and a fill code that is not the input's zero point.
TEST(Int8Conv, PlanarSkipsConstantRowsWithTheSameBytes) {
  std::mt19937 rng(61);
  const int C = 7, H = 40, W = 32, K = 4;
  for (const int out_c : {16, 24})
    for (const int digits : {1, 2}) {
      RandomConv rc = random_conv(rng, C, out_c, K, K, 0, true, 5);
      kernels::set_skip_sums(rc.conv);
      rc.conv.scale_lo.clear();
      for (float v : rc.conv.scale) rc.conv.scale_lo.push_back(v / 127.f);
      const uint8_t fill = 9;
      std::vector<kernels::PixelRect> live(C);
      live[0] = {0, W, 0, H};     // whole
      live[1] = {};               // empty
      live[2] = {3, 17, 5, 13};   // rows 5-12: partly covers output rows 1 and 3
      live[3] = {0, 4, 0, 1};     // one row
      live[4] = {10, 11, 39, 40}; // the last row
      live[5] = {0, W, 16, 24};   // whole output rows 4-5
      live[6] = {};
      std::vector<uint8_t> planes(kernels::planar_bytes(C, H, W), 0);
      for (int c = 0; c < C; ++c)
        for (int y = 0; y < H; ++y)
          for (int x = 0; x < W; ++x) {
            const kernels::PixelRect& r = live[static_cast<std::size_t>(c)];
            const bool in = y >= r.r0 && y < r.r1 && x >= r.c0 && x < r.c1;
            planes[(static_cast<std::size_t>(c) * H + y) * W + x] = in ? static_cast<uint8_t>(rng() % 128) : fill;
          }
      ConvEpilogue e;
      e.relu = true;
      e.out_scale = 0.2f;
      ImageU8 all, skipped;
      all.reset(H / K, W / K, out_c, 1, 0, digits);
      skipped.reset(H / K, W / K, out_c, 1, 0, digits);
      kernels::conv_planar_u8s8(rc.conv, planes.data(), H, W, e, all);
      kernels::conv_planar_u8s8(rc.conv, planes.data(), H, W, e, skipped, live.data(), fill);
      EXPECT_EQ(all.data, skipped.data) << out_c << " channels, " << digits << " digit(s)";
      EXPECT_EQ(all.lo, skipped.lo) << out_c << " channels, " << digits << " digit(s)";
      // The rectangles matter: claiming channel 0 is all fill changes the output.
      live[0] = {};
      kernels::conv_planar_u8s8(rc.conv, planes.data(), H, W, e, skipped, live.data(), fill);
      EXPECT_NE(all.data, skipped.data);
    }
}

// The range choice: ReLU outputs keep zero point 0; two digits cover the whole
// observed range with headroom; one digit at most the observed range.
TEST(Int8Ranges, TwoDigitsCoverEverythingOneDigitClipsTails) {
  std::mt19937 rng(59);
  std::exponential_distribution<float> e(1.f);
  std::vector<float> relu(20000), signed_v(20000);
  float lo = 0, hi = 0, shi = 0;
  for (auto& v : relu) v = e(rng);
  relu[7] = 200.f;  // one far outlier
  for (float v : relu) hi = std::max(hi, v);
  for (auto& v : signed_v) v = e(rng) - 2.f, lo = std::min(lo, v), shi = std::max(shi, v);
  const quant::Range r2 = quant::choose_range(relu, 0.f, hi, 2);
  EXPECT_EQ(r2.zero, 0);
  EXPECT_NEAR(r2.scale * kernels::kMaxActivation, quant::kHeadroom * hi, 1e-4f * hi);
  const quant::Range s2 = quant::choose_range(signed_v, lo, shi, 2);
  EXPECT_GT(s2.zero, 0);
  EXPECT_LE(-s2.scale * static_cast<float>(s2.zero), lo);
  EXPECT_GE(s2.scale * static_cast<float>(kernels::kMaxActivation - s2.zero), shi * 0.99f);
  const quant::Range r1 = quant::choose_range(relu, 0.f, hi, 1);
  EXPECT_EQ(r1.zero, 0);
  EXPECT_LE(r1.scale * kernels::kMaxActivation, hi * 1.0001f) << "one digit: no headroom, tails clipped where that pays";
  // Nothing finite observed: a harmless unit range, not NaN.
  const quant::Range none = quant::choose_range({NAN, INFINITY}, INFINITY, -INFINITY, 2);
  EXPECT_TRUE(std::isfinite(none.scale) && none.scale > 0.f);
}

// Dense in int8 (per-channel weights, two-digit inputs) against fp32 on the
// same weights, and the fused MLP (hidden layer kept u8) against Linear-ReLU-Linear.
TEST(Int8Layers, DenseAndFusedMlpTrackFp32) {
  std::mt19937 rng(61);
  std::normal_distribution<float> g(0.f, 1.f);
  const int in = 64, hidden = 64, out = 401, cols = 23;
  auto f32 = [&](std::vector<int64_t> shape, float sigma) {
    std::vector<float> v(static_cast<std::size_t>(shape[0] * (shape.size() > 1 ? shape[1] : 1)));
    for (auto& x : v) x = sigma * g(rng);
    return Tensor::f32(shape, v);
  };
  TensorFile fp;
  fp.tensors["m.l1.weight"] = f32({hidden, in}, 0.2f);
  fp.tensors["m.l1.bias"] = f32({hidden}, 0.1f);
  fp.tensors["m.l2.weight"] = f32({out, hidden}, 0.2f);
  fp.tensors["m.l2.bias"] = f32({out}, 0.1f);
  layers::Mat x(in, cols);
  for (int i = 0; i < x.size(); ++i) x.data()[i] = 1.5f * g(rng);
  QuantPlan plan;
  const layers::Mlp ref(fp, "m", &plan);
  ASSERT_EQ(plan.size(), 2u);
  const layers::Mat want = ref(x);
  const layers::Mat hidden_ref = ref.l1(x, true);
  // Quantise as `trajrobust quantize` does: per-channel weights, ranges from the observed values.
  TensorFile q = fp;
  const auto put_range = [&](const std::string& point, const layers::Mat& v) {
    const quant::Range r = quant::choose_range({}, v.minCoeff(), v.maxCoeff(), 2);
    q.tensors[quant::range_name(point)] = Tensor::f32({2}, {r.scale, static_cast<float>(r.zero)});
  };
  put_range("m.l1", x);
  put_range("m.l2", hidden_ref);
  for (const char* w : {"m.l1.weight", "m.l2.weight"}) {
    Tensor& t = q.tensors.at(w);
    const int n = static_cast<int>(t.shape[0]), k = static_cast<int>(t.shape[1]);
    const quant::Weights qw = quant::quantize_weights(t.f32_data(), n, k);
    q.tensors[quant::scale_name(w)] = Tensor::f32({n}, qw.scale);
    Tensor i8;
    i8.dtype = "I8";
    i8.shape = t.shape;
    i8.data.resize(qw.q.size());
    std::memcpy(i8.data.data(), qw.q.data(), qw.q.size());
    t = i8;
  }
  const layers::Mlp int8(q, "m", nullptr);
  ASSERT_TRUE(int8.l1.d.int8() && int8.l2.d.int8());
  const layers::Mat got = int8(x), got_unfused = int8.l2(int8.l1(x, true));
  // 8-bit per-channel weights dominate the error: about 1/254 of each row's largest weight per product.
  constexpr float kDenseRelative = 0.02f;
  const float scale = want.cwiseAbs().mean();
  EXPECT_LT((got - want).cwiseAbs().mean(), kDenseRelative * scale);
  EXPECT_LT((got_unfused - want).cwiseAbs().mean(), kDenseRelative * scale);
  // Same results on every ISA: the int8 path is exact up to its float epilogue, which all ISAs round alike.
  for (kernels::Isa isa : kernels::supported_isas()) {
    kernels::set_active_isa(isa);
    const layers::Mat other = int8(x);
    EXPECT_EQ((other - got).cwiseAbs().maxCoeff(), 0.f) << kernels::isa_name(isa);
  }
  kernels::set_active_isa(kernels::supported_isas().back());
}

// The shipped int8 weights load (their plan matches the code) and predict
// what the shipped fp32 weights predict, on generated scenes.
TEST(Int8Shipped, EveryModelTracksItsFp32Weights) {
  testing::TempDir dir;
  DatasetWriteOptions opt;
  opt.scenes_per_shard = 4;
  write_dataset(dir.file("d"), 4, [](uint64_t i) { return synth::generate_scene(77, i); }, opt);
  BatchReader reader(list_shards({dir.file("d")}), 16);
  AgentBatch batch(16);
  ASSERT_TRUE(reader.next(batch));
  ModelInput in(16);
  build_model_input(batch, parse_perturbation("original"), 0, in);
  // Mean position difference relative to the mean distance travelled, most likely mode.
  constexpr double kShippedInt8Relative = 0.02;
  for (const char* m : {"lstm", "motioncnn", "multipath", "multipath_ens"}) {
    ModelOptions o;
    const auto fp32 = make_predictor(m, o);
    o.precision = Precision::kInt8;
    const auto int8 = make_predictor(m, o);
    Prediction a(batch.capacity(), fp32->modes()), b(batch.capacity(), int8->modes());
    fp32->predict(in, a);
    int8->predict(in, b);
    double diff = 0, size = 0;
    for (int s = 0; s < batch.size(); ++s) {
      if (!in.observed(s)) continue;
      for (int k = 0; k < kFutureSteps; ++k) {
        const std::size_t at = a.at(s, 0) + static_cast<std::size_t>(k);
        diff += std::hypot(a.x[at] - b.x[at], a.y[at] - b.y[at]);
        size += std::hypot(a.x[at], a.y[at]);
      }
    }
    ASSERT_GT(size, 0.0) << m;
    EXPECT_LT(diff / size, kShippedInt8Relative) << m;
  }
}


// Per-point digits: quantize gives the points it is told (or the digit search
// finds) one digit, the file records them, and the engine reads them so.
TEST(Int8Digits, OneDigitPointsAreRecordedLoadedAndSearched) {
  testing::TempDir dir;
  DatasetWriteOptions opt;
  opt.scenes_per_shard = 4;
  write_dataset(dir.file("train"), 8, [](uint64_t i) { return synth::generate_scene(91, i); }, opt);
  write_dataset(dir.file("val"), 4, [](uint64_t i) { return synth::generate_scene(92, i); }, opt);
  QuantizeConfig cfg;
  cfg.model = "multipath";
  cfg.weights = default_weights_dir() + "/multipath.safetensors";
  cfg.data = list_shards({dir.file("train")});
  cfg.agents = 64;
  cfg.perturbations = default_calibration_perturbations();
  const auto quantize_into = [&](const std::string& name, const QuantizeConfig& c) {
    std::filesystem::create_directories(dir.file(name));
    QuantizeConfig k = c;
    k.out = dir.file(name) + "/multipath.int8.safetensors";
    const QuantizeResult r = quantize_model(k);
    return std::make_pair(r, read_safetensors(k.out));
  };
  const auto meta = [](const TensorFile& f) { return nlohmann::json::parse(f.metadata.at(quant::kMetaQuantization)); };
  const auto [r2, two] = quantize_into("two", cfg);
  EXPECT_FALSE(meta(two).contains(quant::kMetaDigitsKey));  // all two: the files made before per-point digits
  EXPECT_TRUE(r2.one_digit.empty());
  std::string point;
  for (const auto& q : quant::plan_of(two, "two"))
    if (!q.weight.empty() && !q.point.empty()) point = q.point;
  ASSERT_FALSE(point.empty());

  QuantizeConfig c1 = cfg;
  c1.one_digit = {point};
  const auto [r1, one] = quantize_into("one", c1);
  EXPECT_EQ(meta(one)[quant::kMetaDigitsKey], (nlohmann::json{{point, 1}}));
  EXPECT_EQ(quant::read_range(one, point).digits, 1);
  EXPECT_EQ(quant::read_range(two, point).digits, 2);
  EXPECT_NE(quant::read_range(one, point).scale, quant::read_range(two, point).scale);  // the one-digit method's range
  for (const auto& q : quant::plan_of(one, "one"))
    if (!q.point.empty() && q.point != point) {
      EXPECT_EQ(quant::read_range(one, q.point).digits, 2) << q.point;
    }
  {  // The engine reads the point in one digit: close to, not equal to, the two-digit file's predictions.
    BatchReader reader(list_shards({dir.file("val")}), 16);
    AgentBatch batch(16);
    ASSERT_TRUE(reader.next(batch));
    ModelInput in(16);
    build_model_input(batch, parse_perturbation("original"), 0, in);
    const auto a = make_predictor("multipath", {dir.file("two"), Backend::kEngine, Precision::kInt8, {}});
    const auto b = make_predictor("multipath", {dir.file("one"), Backend::kEngine, Precision::kInt8, {}});
    Prediction pa(16, a->modes()), pb(16, b->modes());
    a->predict(in, pa);
    b->predict(in, pb);
    double diff = 0, size = 0;
    for (int s = 0; s < batch.size(); ++s)
      for (int k = 0; k < kFutureSteps && in.observed(s); ++k) {
        const std::size_t at = pa.at(s, 0) + static_cast<std::size_t>(k);
        ASSERT_TRUE(std::isfinite(pb.x[at]) && std::isfinite(pb.y[at]));
        diff += std::hypot(pa.x[at] - pb.x[at], pa.y[at] - pb.y[at]);
        size += std::hypot(pa.x[at], pa.y[at]);
      }
    EXPECT_GT(diff, 0.0);
    EXPECT_LT(diff / size, 0.1);
  }
  {  // A digit count other than 1 or 2 is a one-line error naming the point.
    TensorFile bad = one;
    auto j = meta(bad);
    j[quant::kMetaDigitsKey][point] = 3;
    bad.metadata[quant::kMetaQuantization] = j.dump();
    std::filesystem::create_directories(dir.file("bad"));
    write_safetensors(dir.file("bad") + "/multipath.int8.safetensors", bad);
    try {
      make_predictor("multipath", {dir.file("bad"), Backend::kEngine, Precision::kInt8, {}});
      ADD_FAILURE() << "loaded a point of 3 digits";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(point), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("digits"), std::string::npos) << e.what();
    }
  }
  {  // A point the model does not have is named with the flag.
    QuantizeConfig c = cfg;
    c.one_digit = {"no_such_point"};
    c.out = dir.file("never.safetensors");
    try {
      quantize_model(c);
      ADD_FAILURE() << "quantised with an unknown point";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("--one-digit"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("no_such_point"), std::string::npos) << e.what();
    }
    EXPECT_FALSE(std::filesystem::exists(c.out));
  }
  // The search: largest MACs first; a point stays one digit only within the budget.
  for (double budget : {1e-12, 0.05}) {
    QuantizeConfig c = cfg;
    c.digit_budget = budget;
    c.search_data = list_shards({dir.file("val")});
    c.search_agents = 64;
    const auto [r, file] = quantize_into(budget < 1e-6 ? "search_tight" : "search_loose", c);
    ASSERT_GE(r.trials.size(), 30u);
    std::vector<std::string> kept;
    for (std::size_t i = 0; i < r.trials.size(); ++i) {
      if (i > 0) {
        EXPECT_GE(r.trials[i - 1].macs, r.trials[i].macs);
      }
      if (r.trials[i].one_digit) {
        EXPECT_LE(r.trials[i].error, budget);
        kept.push_back(r.trials[i].point);
      } else {
        EXPECT_GT(r.trials[i].error, budget);
      }
    }
    std::sort(kept.begin(), kept.end());
    EXPECT_EQ(kept, r.one_digit);
    for (const auto& p : kept) EXPECT_EQ(quant::read_range(file, p).digits, 1) << p;
    EXPECT_EQ(meta(file)["calibration"]["digit_search"]["trials"].size(), r.trials.size());
    if (budget > 0.01) {
      EXPECT_FALSE(kept.empty()) << "a 5% budget kept every point at two digits";
    }
  }
}

}  // namespace
}  // namespace trajrobust
