// Every kernel on every ISA this machine has, against its scalar twin, on
// random inputs with ragged sizes, with named error budgets.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <cmath>
#include <random>
#include <vector>

#include "kernels/kernels.h"
#include "kernels/rng_spec.h"

namespace trajrobust::kernels {
namespace {

// Error budgets, relative to the magnitude of the values involved.
constexpr float kFrameTolerance = 2e-6f;      // fma vs separate multiply-add, |coordinates| up to 5 km
constexpr float kSumTolerance = 1e-5f;        // reassociated float sums
constexpr float kGaussianTolerance = 2e-5f;   // polynomial log / cos against libm, in units of sigma
constexpr float kCvTolerance = 1e-6f;
constexpr float kCoverageTolerance = 1e-5f;   // box coverage: fma in the box-frame transform
constexpr float kCellTolerance = 2e-6f;       // LSTM cell: polynomial exp vs libm, outputs in (-1, 1)
constexpr float kSoftmaxTolerance = 1e-6f;    // probabilities
constexpr float kAttentionTolerance = 1e-5f;  // reassociated dot products, |values| <= 2

const std::vector<std::size_t> kSizes = {0, 1, 7, 8, 9, 15, 16, 17, 31, 80, 91, 257};

std::vector<Isa> simd_isas() {
  std::vector<Isa> out;
  for (Isa i : supported_isas())
    if (i != Isa::kScalar) out.push_back(i);
  return out;
}

std::vector<float> random_floats(std::size_t n, float lo, float hi, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

std::vector<uint8_t> random_mask(std::size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> m(n);
  for (auto& b : m) b = static_cast<uint8_t>(rng() % 3 == 0 ? 0 : 1 + rng() % 2);  // flags may be any non-zero byte
  return m;
}

class KernelsVsScalar : public ::testing::TestWithParam<Isa> {
 protected:
  const KernelTable& simd() const { return kernels_for(GetParam()); }
  const KernelTable& ref() const { return kernels_for(Isa::kScalar); }
};

TEST_P(KernelsVsScalar, FrameTransformsAndRotation) {
  for (std::size_t n : kSizes) {
    const auto x = random_floats(n, -5000, 5000, 1), y = random_floats(n, -5000, 5000, 2);
    const Frame f{1234.5f, -2345.25f, std::cos(0.7f), std::sin(0.7f)};
    std::vector<float> ax(n), ay(n), bx(n), by(n);
    ref().to_frame(x.data(), y.data(), ax.data(), ay.data(), n, f);
    simd().to_frame(x.data(), y.data(), bx.data(), by.data(), n, f);
    for (std::size_t i = 0; i < n; ++i) {
      EXPECT_NEAR(ax[i], bx[i], kFrameTolerance * 10000) << n << " " << i;
      EXPECT_NEAR(ay[i], by[i], kFrameTolerance * 10000) << n << " " << i;
    }
    ref().from_frame(ax.data(), ay.data(), bx.data(), by.data(), n, f);
    std::vector<float> cx(n), cy(n);
    simd().from_frame(ax.data(), ay.data(), cx.data(), cy.data(), n, f);
    for (std::size_t i = 0; i < n; ++i) {
      EXPECT_NEAR(bx[i], cx[i], kFrameTolerance * 10000);
      EXPECT_NEAR(by[i], cy[i], kFrameTolerance * 10000);
    }
    ref().rotate(x.data(), y.data(), ax.data(), ay.data(), n, f.cos_h, f.sin_h);
    simd().rotate(x.data(), y.data(), bx.data(), by.data(), n, f.cos_h, f.sin_h);
    for (std::size_t i = 0; i < n; ++i) EXPECT_NEAR(ax[i], bx[i], kFrameTolerance * 10000);
  }
}

TEST_P(KernelsVsScalar, FrameRoundTrip) {
  const std::size_t n = 91;
  const auto x = random_floats(n, -5000, 5000, 3), y = random_floats(n, -5000, 5000, 4);
  const Frame f{-3000.f, 4000.f, std::cos(-2.1f), std::sin(-2.1f)};
  std::vector<float> ax(n), ay(n), bx(n), by(n);
  for (const KernelTable* t : {&ref(), &simd()}) {
    t->to_frame(x.data(), y.data(), ax.data(), ay.data(), n, f);
    t->from_frame(ax.data(), ay.data(), bx.data(), by.data(), n, f);
    for (std::size_t i = 0; i < n; ++i) {
      EXPECT_NEAR(bx[i], x[i], kFrameTolerance * 10000);
      EXPECT_NEAR(by[i], y[i], kFrameTolerance * 10000);
    }
  }
}

TEST_P(KernelsVsScalar, ConstantVelocity) {
  for (std::size_t n : kSizes) {
    std::vector<float> ax(n), ay(n), bx(n), by(n);
    ref().cv_extrapolate(10.f, -20.f, 12.5f, -3.25f, 0.1f, 0.1f, ax.data(), ay.data(), n);
    simd().cv_extrapolate(10.f, -20.f, 12.5f, -3.25f, 0.1f, 0.1f, bx.data(), by.data(), n);
    for (std::size_t i = 0; i < n; ++i) {
      EXPECT_NEAR(ax[i], bx[i], kCvTolerance * (10.f + 12.5f * (1 + i)));
      EXPECT_NEAR(ay[i], by[i], kCvTolerance * (20.f + 3.25f * (1 + i)));
    }
  }
}

TEST_P(KernelsVsScalar, DistancesAndMaskedSums) {
  for (std::size_t n : kSizes) {
    const auto ax = random_floats(n, -50, 50, 5), ay = random_floats(n, -50, 50, 6);
    const auto bx = random_floats(n, -50, 50, 7), by = random_floats(n, -50, 50, 8);
    std::vector<float> d0(n), d1(n);
    ref().distances(ax.data(), ay.data(), bx.data(), by.data(), d0.data(), n);
    simd().distances(ax.data(), ay.data(), bx.data(), by.data(), d1.data(), n);
    for (std::size_t i = 0; i < n; ++i) EXPECT_NEAR(d0[i], d1[i], 1e-6f * (1 + d0[i]));
    const auto mask = random_mask(n, 9);
    const float s0 = ref().masked_sum(d0.data(), mask.data(), n), s1 = simd().masked_sum(d0.data(), mask.data(), n);
    EXPECT_NEAR(s0, s1, kSumTolerance * (1 + std::abs(s0))) << n;
  }
}

TEST_P(KernelsVsScalar, GaussianNoiseFollowsTheSpec) {
  for (std::size_t n : kSizes) {
    auto a = random_floats(n, -100, 100, 10);
    auto b = a;
    const auto mask = random_mask(n, 11);
    const RngKey key{0xDEADBEEFu, 0x12345u};
    ref().add_gaussian(a.data(), mask.data(), n, key, 17, 0.5f);
    simd().add_gaussian(b.data(), mask.data(), n, key, 17, 0.5f);
    for (std::size_t i = 0; i < n; ++i) {
      EXPECT_NEAR(a[i], b[i], kGaussianTolerance * 0.5f + 1e-5f * std::abs(a[i])) << n << " " << i;
    }
  }
}

TEST_P(KernelsVsScalar, DropoutIsExactlyTheSpec) {
  for (std::size_t n : kSizes) {
    std::vector<uint8_t> a(n, 1), b(n, 1);
    const RngKey key{99u, 7u};
    ref().dropout(a.data(), n, key, 3, 0.3f);
    simd().dropout(b.data(), n, key, 3, 0.3f);
    EXPECT_EQ(a, b);
  }
}

TEST_P(KernelsVsScalar, BoxCoverageMatchesAndStaysInside) {
  constexpr int kSize = 224;
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> pos(-20.f, 244.f), ang(-3.2f, 3.2f), half(0.f, 12.f);
  std::vector<BoxPx> boxes;
  for (int i = 0; i < 200; ++i) {
    const float a = ang(rng);
    boxes.push_back({pos(rng), pos(rng), std::cos(a), std::sin(a), half(rng), half(rng) * 0.3f});
  }
  // Ragged and degenerate cases: a point-sized box, one off the raster, one on a corner, NaN.
  boxes.push_back({100.3f, 50.7f, 1.f, 0.f, 0.f, 0.f});
  boxes.push_back({-500.f, 30.f, 1.f, 0.f, 3.f, 1.f});
  boxes.push_back({0.f, 223.f, 0.6f, 0.8f, 5.f, 2.f});
  boxes.push_back({std::nanf(""), 10.f, 1.f, 0.f, 3.f, 1.f});
  boxes.push_back({1e30f, 10.f, 1.f, 0.f, 3.f, 1.f});
  std::vector<float> a(kSize * kSize, 0.f), b(kSize * kSize, 0.f);
  for (const BoxPx& box : boxes) {
    const PixelRect ra = ref().draw_box(a.data(), kSize, box), rb = simd().draw_box(b.data(), kSize, box);
    // Each reports the pixels it visited: box_pixel_rect, which bounds the canvas's touched rectangles.
    const PixelRect want = box_pixel_rect(box, kSize);
    for (const PixelRect& r : {ra, rb})
      ASSERT_TRUE(r.c0 == want.c0 && r.c1 == want.c1 && r.r0 == want.r0 && r.r1 == want.r1) << box.cx << "," << box.cy;
  }
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_NEAR(a[i], b[i], kCoverageTolerance) << i;
    ASSERT_GE(a[i], 0.f);
    ASSERT_LE(a[i], 1.f);
  }
  // An axis-aligned 4 x 2 px box on pixel borders covers exactly its 8 pixels.
  std::vector<float> c(kSize * kSize, 0.f);
  simd().draw_box(c.data(), kSize, {50.5f, 60.5f, 1.f, 0.f, 2.f, 1.f});
  double ink = 0;
  for (float v : c) ink += v;
  EXPECT_NEAR(ink, 8.0, 1e-4);
}

// draw_box visits only box_pixel_rect, so every pixel it would light must lie
// inside: outside the rectangle, each pixel centre's signed distance to the
// box (in double) is at least half a pixel plus a margin above any float
// rounding of the kernels, where edge_coverage is exactly zero. Boxes at every
// angle, axis-aligned ones with sides exactly half a pixel from pixel centres,
// point-sized ones and boxes over the channel's borders.
TEST(Kernels, BoxPixelRectHoldsEveryLitPixel) {
  constexpr int kSize = 64;
  std::mt19937 rng(61);
  std::uniform_real_distribution<float> pos(-6.f, kSize + 6.f), ang(-3.2f, 3.2f), half(0.f, 9.f);
  long inside = 0, near = 0;
  for (int i = 0; i < 4000; ++i) {
    BoxPx b;
    const float a = i % 5 == 0 ? 0.f : (i % 5 == 1 ? 1.5707964f : ang(rng));
    b.ux = std::cos(a);
    b.uy = std::sin(a);
    b.half_length = i % 13 == 0 ? 0.f : half(rng);
    b.half_width = i % 13 == 0 ? 0.f : half(rng) * 0.4f;
    b.cx = pos(rng);
    b.cy = pos(rng);
    if (i % 5 == 0) {  // sides at half a pixel from pixel centres: their neighbours' coverage is exactly zero
      b.cx = std::round(b.cx) + b.half_length - std::round(b.half_length);
      b.cy = std::round(b.cy) + b.half_width - std::round(b.half_width);
    }
    const PixelRect r = box_pixel_rect(b, kSize);
    for (int row = 0; row < kSize; ++row)
      for (int col = 0; col < kSize; ++col) {
        if (row >= r.r0 && row < r.r1 && col >= r.c0 && col < r.c1) {
          ++inside;
          continue;
        }
        const double dx = col - static_cast<double>(b.cx), dy = row - static_cast<double>(b.cy);
        const double qx = std::fabs(b.ux * dx + b.uy * dy) - b.half_length, qy = std::fabs(b.ux * dy - b.uy * dx) - b.half_width;
        const double sd = std::hypot(std::max(qx, 0.0), std::max(qy, 0.0)) + std::min(std::max(qx, qy), 0.0);
        ASSERT_GE(sd, 0.5 + 1e-3) << "box " << i << " at (" << b.cx << ", " << b.cy << ") lights pixel (" << col << ", " << row
                                  << ") outside its rectangle";
        near += sd < 1.0;
      }
  }
  EXPECT_GT(near, 1000);  // pixels just outside are checked, not only far ones
  EXPECT_GT(inside, 100000);
}

// The binning's and box_pixel_rect's rounding: std::floor's and std::ceil's ints.
TEST(Kernels, FloorIntAndCeilIntAreFloorAndCeil) {
  std::mt19937 rng(59);
  std::uniform_real_distribution<float> u(-400.f, 400.f);
  std::vector<float> vs = {0.f, -0.f, 1.f, -1.f, 0.5f, -0.5f, 15.999999f, -15.999999f, 16.f, -16.f, 8388607.5f, -8388607.5f, 1e9f, -1e9f,
                           std::nextafter(0.f, 1.f), std::nextafter(0.f, -1.f), std::nextafter(-3.f, 0.f), std::nextafter(-3.f, -4.f)};
  for (int i = 0; i < 100000; ++i) vs.push_back(u(rng));
  for (float v : vs) {
    ASSERT_EQ(floor_int(v), static_cast<int>(std::floor(v))) << v;
    ASSERT_EQ(ceil_int(v), static_cast<int>(std::ceil(v))) << v;
  }
}

TEST_P(KernelsVsScalar, TileSegmentCoverageAndCompositeMatch) {
  constexpr int T = kTile;
  std::mt19937 rng(23);
  std::uniform_real_distribution<float> pos(-4.f, 20.f);
  std::vector<float> a(T * T, 0.f), b(T * T, 0.f);
  for (int i = 0; i < 300; ++i) {
    const float x0 = pos(rng), y0 = pos(rng);
    const bool dot = i % 17 == 0;  // zero-length segments too
    const float x1 = dot ? x0 : pos(rng), y1 = dot ? y0 : pos(rng);
    const int r0 = static_cast<int>(rng() % T), r1 = r0 + 1 + static_cast<int>(rng() % (T - r0));
    ref().tile_segment(a.data(), r0, r1, x0, y0, x1, y1, 0.625f);
    simd().tile_segment(b.data(), r0, r1, x0, y0, x1, y1, 0.625f);
  }
  for (int i = 0; i < T * T; ++i) ASSERT_NEAR(a[i], b[i], kCoverageTolerance) << i;
  // The tile at column 5, row 2 of three 40-wide planes of 20 rows (as a tile of the raster's road planes).
  constexpr std::size_t kStride = 40, kPlane = kStride * 20, kAt = 2 * kStride + 5;
  std::vector<float> ra(3 * kPlane, 0.2f), rb(3 * kPlane, 0.2f);
  const float colour[3] = {0.9f, 0.27f, 0.5f};
  ref().tile_composite(ra.data() + kAt, kPlane, kStride, a.data(), colour, 3, 11);
  simd().tile_composite(rb.data() + kAt, kPlane, kStride, a.data(), colour, 3, 11);
  for (std::size_t i = 0; i < 3 * kPlane; ++i) {
    ASSERT_NEAR(ra[i], rb[i], kCoverageTolerance) << i;
    const auto row = static_cast<int>((i % kPlane) / kStride) - 2, col = static_cast<int>(i % kStride) - 5;
    if (row < 3 || row >= 11 || col < 0 || col >= T) {
      ASSERT_EQ(rb[i], 0.2f) << "pixels outside the tile's rows [3, 11) are untouched: " << i;
    } else {
      const float c = colour[i / kPlane], v = a[static_cast<std::size_t>(row * T + col)];
      ASSERT_NEAR(rb[i], 0.2f + (c - 0.2f) * v, 1e-6f) << i;
    }
  }
}

// Random u8 activations (<= kMaxActivation) and s8 weights.
struct Int8Case {
  int m, n, k;
  std::vector<uint8_t> a;  // [m][lda]
  std::size_t lda;
  std::vector<int8_t> w;   // [n][k]
  PackedS8 p;
  Int8Case(std::mt19937& rng, int m_, int n_, int k_) : m(m_), n(n_), k(k_) {
    lda = static_cast<std::size_t>((k + 3) / 4 * 4 + 5);  // ragged stride, padding bytes filled with junk
    a.resize(static_cast<std::size_t>(m) * lda);
    w.resize(static_cast<std::size_t>(n) * k);
    for (auto& v : a) v = static_cast<uint8_t>(rng() % (kMaxActivation + 1));
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(rng() % 256) - 128);
    p = pack_s8(w.data(), n, k);
  }
  int32_t naive(int i, int j) const {
    int32_t s = 0;
    for (int t = 0; t < k; ++t) s += a[static_cast<std::size_t>(i) * lda + t] * w[static_cast<std::size_t>(j) * k + t];
    return s;
  }
  GemmA operand() const { return GemmA{a.data(), lda, m}; }
};

TEST_P(KernelsVsScalar, Int8GemmIsExactOnRaggedAndRealShapes) {
  std::mt19937 rng(29);
  // Ragged sizes around the vector widths and the register tiles (12 / 8 / 6
  // rows, 1-4 blocks of 16 channels), and the models' real layer shapes
  // (MotionCNN's stem: 400 inputs x 16 channels; its 3x3 layers; MultiPath++'s
  // 64-wide MLPs and 401-output head; the LSTM's 512 gates).
  const int shapes[][3] = {{1, 1, 1},     {3, 15, 3},   {4, 16, 4},    {5, 17, 5},     {17, 33, 31},  {7, 96, 64},
                           {9, 16, 400},  {64, 64, 64}, {2, 130, 13},  {13, 1, 7},     {25, 48, 20},  {23, 80, 12},
                           {49, 96, 864}, {96, 64, 64}, {6, 401, 64},  {32, 512, 128}, {100, 32, 144}};
  for (const auto& sh : shapes) {
    Int8Case t(rng, sh[0], sh[1], sh[2]);
    // The extremes too: every activation at its maximum and weights at -128.
    if (t.m == 64) {
      std::fill(t.a.begin(), t.a.end(), static_cast<uint8_t>(kMaxActivation));
      std::fill(t.w.begin(), t.w.end(), int8_t{-128});
      t.p = pack_s8(t.w.data(), t.n, t.k);
    }
    std::vector<int32_t> ref_c(static_cast<std::size_t>(t.m) * t.n), c(ref_c.size(), -7);
    GemmOut o;
    o.kind = GemmOut::kS32;
    o.map = RowMap::dense(static_cast<std::size_t>(t.n));
    o.data = ref_c.data();
    ref().gemm_u8s8(t.operand(), t.p, o);
    o.data = c.data();
    simd().gemm_u8s8(t.operand(), t.p, o);
    for (int i = 0; i < t.m; ++i)
      for (int j = 0; j < t.n; ++j) {
        const int32_t naive = t.naive(i, j);
        ASSERT_EQ(ref_c[static_cast<std::size_t>(i) * t.n + j], naive) << t.m << "x" << t.n << "x" << t.k;
        ASSERT_EQ(c[static_cast<std::size_t>(i) * t.n + j], naive) << t.m << "x" << t.n << "x" << t.k << " at " << i << "," << j;
      }
    for (int j = 0; j < t.n; ++j) {
      int32_t sum = 0;
      for (int q = 0; q < t.k; ++q) sum += t.w[static_cast<std::size_t>(j) * t.k + q];
      ASSERT_EQ(t.p.col_sum[static_cast<std::size_t>(j)], sum);
    }
  }
}

// The fused epilogues: dequantise with a zero point, bias, u8 residual, ReLU,
// requantise, into a row map with skipped rows. Every ISA gives the same bytes.
TEST_P(KernelsVsScalar, Int8GemmEpiloguesAreBitIdentical) {
  std::mt19937 rng(31);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (const auto& sh : {std::array<int, 3>{30, 16, 144}, {29, 96, 64}, {13, 40, 7}, {7, 64, 576}}) {
    Int8Case t(rng, sh[0], sh[1], sh[2]);
    std::vector<float> scale(static_cast<std::size_t>(t.n)), bias(scale.size());
    for (auto& v : scale) v = 1e-3f * (1.f + u(rng));
    for (auto& v : bias) v = u(rng);
    // Rows in groups of 10 of which 8 exist, as a stride-1 convolution on a padded grid.
    const RowMap map{10, 8, static_cast<std::size_t>(8 * t.n + 3), static_cast<std::size_t>(t.n)};
    const std::size_t out_size = static_cast<std::size_t>(t.m / 10 + 1) * map.group_stride;
    std::vector<uint8_t> res(out_size);
    for (auto& v : res) v = static_cast<uint8_t>(rng() % 128);
    // A low digit for the two-digit paths (same layout as the activations).
    std::vector<uint8_t> a_lo(t.a.size()), res_lo(res.size());
    for (auto& v : a_lo) v = static_cast<uint8_t>(rng() % 128);
    for (auto& v : res_lo) v = static_cast<uint8_t>(rng() % 128);
    std::vector<float> scale_lo(scale.size());
    for (std::size_t j = 0; j < scale.size(); ++j) scale_lo[j] = scale[j] / 127.f;
    // Every combination the u8 epilogues specialise on: input digits,
    // residual digits (0: none), output digits and relu.
    for (int digits : {1, 2})
    for (GemmOut::Kind kind : {GemmOut::kF32, GemmOut::kU8})
    for (int res_digits : {0, 1, 2})
    for (int out_digits : {1, 2})
    for (bool relu : {false, true}) {
      if (kind == GemmOut::kF32 && out_digits == 2) continue;
      const bool with_res = res_digits > 0;
      GemmOut o;
      o.kind = kind;
      o.map = map;
      o.scale = scale.data();
      o.bias = bias.data();
      o.a_zero = 37;
      o.relu = relu;
      if (with_res) o.residual = res.data(), o.res_map = map, o.res_scale = 0.01f, o.res_zero = 5;
      if (res_digits == 2) o.residual_lo = res_lo.data(), o.res_scale_lo = 0.01f / 127.f;
      o.out_scale = 1.f / 40.f;
      o.out_inv_scale = 40.f;
      o.out_inv_lo = 40.f * 127.f;
      o.out_zero = 20;
      GemmA a = t.operand();
      if (digits == 2) {
        a.lo = a_lo.data();
        o.scale_lo = scale_lo.data();
      }
      const std::size_t bytes = out_size * (kind == GemmOut::kU8 ? 1 : 4);
      std::vector<char> ref_out(bytes, 0), out(bytes, 0);
      std::vector<uint8_t> ref_lo(out_size, 0), got_lo(out_size, 0);
      o.data = ref_out.data();
      if (out_digits == 2) o.data_lo = ref_lo.data();
      ref().gemm_u8s8(a, t.p, o);
      o.data = out.data();
      if (out_digits == 2) o.data_lo = got_lo.data();
      simd().gemm_u8s8(a, t.p, o);
      ASSERT_EQ(ref_out, out) << t.m << "x" << t.n << "x" << t.k << " kind " << kind << " residual digits " << res_digits << " digits "
                              << digits << " out digits " << out_digits << " relu " << relu;
      ASSERT_EQ(ref_lo, got_lo) << "low digits, " << t.m << "x" << t.n << "x" << t.k;
      if (digits == 2 || res_digits == 2) continue;  // the spot check below is the one-digit definition
      // Spot-check the reference against the definition.
      for (int i : {0, 9, 11, t.m - 1}) {
        if (i >= t.m || i % 10 >= 8) continue;
        const int j = t.n - 1;
        const std::size_t at = static_cast<std::size_t>(i / 10) * map.group_stride + static_cast<std::size_t>(i % 10) * map.ld + j;
        float v = std::fma(scale[j], static_cast<float>(t.naive(i, j) - 37 * t.p.col_sum[j]), bias[j]);
        if (with_res) v = std::fma(0.01f, static_cast<float>(res[at] - 5), v);
        if (relu) v = std::max(v, 0.f);
        if (kind == GemmOut::kF32) {
          float got;
          std::memcpy(&got, ref_out.data() + at * 4, 4);
          ASSERT_EQ(got, v) << t.m << "x" << t.n << " row " << i;
        } else {
          const int q = std::clamp(static_cast<int>(std::nearbyint(v * 40.f)) + 20, 0, kMaxActivation);
          ASSERT_EQ(static_cast<uint8_t>(ref_out[at]), q);
        }
      }
      // Rows the map skips are never written.
      if (kind == GemmOut::kF32) {
        float skipped;
        std::memcpy(&skipped, out.data() + (8 * map.ld) * 4, 4);
        ASSERT_EQ(skipped, 0.f);
      }
    }
  }
}

// A 3x3 convolution as an implicit GEMM over a zero-padded image: taps are
// offsets into the padded input, rows run over the padded grid and the two
// border columns per row are dropped by the row map.
TEST_P(KernelsVsScalar, Int8GemmImplicitConvolutionMatchesDirect) {
  std::mt19937 rng(37);
  for (const auto& sh : {std::array<int, 3>{7, 7, 16}, {14, 9, 32}, {5, 3, 4}}) {
    const int h = sh[0], wd = sh[1], c = sh[2], n = 24, wp = wd + 2;
    std::vector<uint8_t> img(static_cast<std::size_t>(gemm_readable_rows(h * wp) + 3 * wp) * c, 0);
    std::vector<uint8_t> plain(static_cast<std::size_t>(h) * wd * c);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < wd; ++x)
        for (int q = 0; q < c; ++q) {
          const auto v = static_cast<uint8_t>(rng() % 128);
          plain[(static_cast<std::size_t>(y) * wd + x) * c + q] = v;
          img[(static_cast<std::size_t>(y + 1) * wp + x + 1) * c + q] = v;
        }
    std::vector<int8_t> w(static_cast<std::size_t>(n) * 9 * c);  // [n][tap][c]
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(rng() % 256) - 128);
    const PackedS8 p = pack_s8(w.data(), n, 9 * c);
    int32_t taps[9];
    for (int ky = 0; ky < 3; ++ky)
      for (int kx = 0; kx < 3; ++kx) taps[ky * 3 + kx] = (ky * wp + kx) * c;
    const GemmA a{img.data(), static_cast<std::size_t>(c), h * wp, taps, 9};
    GemmOut o;
    o.kind = GemmOut::kS32;
    o.map = RowMap{wp, wd, static_cast<std::size_t>(wd) * n, static_cast<std::size_t>(n)};
    std::vector<int32_t> ref_c(static_cast<std::size_t>(h) * wd * n), got(ref_c.size());
    o.data = ref_c.data();
    ref().gemm_u8s8(a, p, o);
    o.data = got.data();
    simd().gemm_u8s8(a, p, o);
    ASSERT_EQ(ref_c, got);
    // Stride 1 with rows in groups of the output's width (7, 9, 3: three-row
    // tiles take any grouping; taller ones fall back to three rows).
    {
      GemmA g{img.data(), static_cast<std::size_t>(c), h * wd, taps, 9};
      g.group = wd;
      g.group_stride = static_cast<std::size_t>(wp * c);
      GemmOut og = o;
      og.map = RowMap{wd, wd, static_cast<std::size_t>(wd) * n, static_cast<std::size_t>(n)};
      std::vector<int32_t> g1(ref_c.size());
      og.data = g1.data();
      simd().gemm_u8s8(g, p, og);
      ASSERT_EQ(ref_c, g1) << "stride 1 in groups of " << wd << ", " << h << "x" << wd;
    }
    // Stride 2 over the same image: rows in groups of one output row (width
    // rounded up to a multiple of 3), two input rows between groups.
    {
      const int oh = (h - 1) / 2 + 1, ow = (wd - 1) / 2 + 1, group = (ow + 2) / 3 * 3;
      GemmA g{img.data(), static_cast<std::size_t>(2 * c), oh * group, taps, 9};
      g.group = group;
      g.group_stride = static_cast<std::size_t>(2 * wp * c);
      GemmOut og;
      og.kind = GemmOut::kS32;
      og.map = RowMap{group, ow, static_cast<std::size_t>(ow) * n, static_cast<std::size_t>(n)};
      std::vector<int32_t> r2(static_cast<std::size_t>(oh) * ow * n), g2(r2.size());
      og.data = r2.data();
      ref().gemm_u8s8(g, p, og);
      og.data = g2.data();
      simd().gemm_u8s8(g, p, og);
      ASSERT_EQ(r2, g2) << "stride 2, " << h << "x" << wd;
      // Output (1, 1) reads input rows 1..3, columns 1..3.
      if (oh > 2 && ow > 2) {
        int32_t s2 = 0;
        for (int ky = 0; ky < 3; ++ky)
          for (int kx = 0; kx < 3; ++kx)
            for (int q = 0; q < c; ++q)
              if (1 + ky < h && 1 + kx < wd)  // outside: the zero border
                s2 += plain[(static_cast<std::size_t>(1 + ky) * wd + 1 + kx) * c + q] * w[(static_cast<std::size_t>(ky) * 3 + kx) * c + q];
        ASSERT_EQ(r2[(static_cast<std::size_t>(1) * ow + 1) * n], ref_c[(static_cast<std::size_t>(2) * wd + 2) * n]) << "stride-1 output (2, 2) has the same window";
        ASSERT_EQ(r2[(static_cast<std::size_t>(1) * ow + 1) * n], s2);
      }
    }
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < wd; ++x)
        for (int j = 0; j < n; j += 7) {
          int32_t s = 0;
          for (int ky = 0; ky < 3; ++ky)
            for (int kx = 0; kx < 3; ++kx) {
              const int iy = y + ky - 1, ix = x + kx - 1;
              if (iy < 0 || iy >= h || ix < 0 || ix >= wd) continue;
              for (int q = 0; q < c; ++q)
                s += plain[(static_cast<std::size_t>(iy) * wd + ix) * c + q] * w[(static_cast<std::size_t>(j) * 9 + ky * 3 + kx) * c + q];
            }
          ASSERT_EQ(ref_c[(static_cast<std::size_t>(y) * wd + x) * n + j], s) << y << "," << x << "," << j;
        }
  }
}

// Some of the taps only, each against its own stretch of the weights, with
// the accumulators started from per-channel values (what a planar convolution
// skipping constant input rows does): every ISA gives the definition's sums,
// also with no tap at all, tails of rows, and channels that are not a
// multiple of 16; and with two digits and the u8 epilogue, the same bytes.
TEST_P(KernelsVsScalar, Int8GemmTapSubsetStartsFromGivenSums) {
  std::mt19937 rng(53);
  const int taps_all = 12, k_tap = 4, k = taps_all * k_tap, stride = 4;
  for (const int m : {56, 7, 25})
    for (const int n : {16, 24, 40}) {
      std::vector<int8_t> w(static_cast<std::size_t>(n) * k);
      for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(rng() % 256) - 128);
      const PackedS8 p = pack_s8(w.data(), n, k);
      // Tap t reads row i's bytes at i * stride + t * 1000 (planes 1000 bytes apart).
      std::vector<uint8_t> a(static_cast<std::size_t>(taps_all) * 1000 + gemm_readable_rows(m) * stride + 64), a_lo(a.size());
      for (auto& v : a) v = static_cast<uint8_t>(rng() % (kMaxActivation + 1));
      for (auto& v : a_lo) v = static_cast<uint8_t>(rng() % (kMaxActivation + 1));
      for (const std::vector<int>& kept : {std::vector<int>{0, 3, 4, 10}, std::vector<int>{}, std::vector<int>{11}}) {
        int32_t off[kMaxTaps], first[kMaxTaps];
        for (std::size_t q = 0; q < kept.size(); ++q) {
          off[q] = kept[q] * 1000;
          first[q] = kept[q] * k_tap;
        }
        std::vector<int32_t> init(static_cast<std::size_t>(p.n_pad));
        for (auto& v : init) v = static_cast<int32_t>(rng() % 20001) - 10000;
        GemmA ga{a.data(), static_cast<std::size_t>(stride), m, off, static_cast<int>(kept.size())};
        ga.tap_first = first;
        ga.tap_k = k_tap;
        ga.acc_init = init.data();
        std::vector<int32_t> ref_c(static_cast<std::size_t>(m) * n), got(ref_c.size(), -7);
        GemmOut o;
        o.kind = GemmOut::kS32;
        o.map = RowMap::dense(static_cast<std::size_t>(n));
        o.data = ref_c.data();
        ref().gemm_u8s8(ga, p, o);
        o.data = got.data();
        simd().gemm_u8s8(ga, p, o);
        for (int i = 0; i < m; ++i)
          for (int j = 0; j < n; ++j) {
            int32_t s = init[static_cast<std::size_t>(j)];
            for (const int t : kept)
              for (int q = 0; q < k_tap; ++q)
                s += a[static_cast<std::size_t>(i) * stride + static_cast<std::size_t>(t) * 1000 + q] * w[static_cast<std::size_t>(j) * k + t * k_tap + q];
            ASSERT_EQ(ref_c[static_cast<std::size_t>(i) * n + j], s) << m << "x" << n << " taps " << kept.size() << " at " << i << "," << j;
            ASSERT_EQ(got[static_cast<std::size_t>(i) * n + j], s) << m << "x" << n << " taps " << kept.size() << " at " << i << "," << j;
          }
        // Two digits into u8 (the low digit's sums start from 0).
        std::vector<float> scale(static_cast<std::size_t>(n), 1e-3f), scale_lo(static_cast<std::size_t>(n), 1e-3f / 127.f);
        GemmA g2 = ga;
        g2.lo = a_lo.data();
        GemmOut u;
        u.kind = GemmOut::kU8;
        u.map = RowMap::dense(static_cast<std::size_t>(n));
        u.scale = scale.data();
        u.scale_lo = scale_lo.data();
        u.a_zero = 11;
        u.out_scale = 0.05f;
        u.out_inv_scale = 20.f;
        u.out_inv_lo = 20.f * 127.f;
        u.out_zero = 60;
        std::vector<uint8_t> rh(ref_c.size()), rl(ref_c.size()), gh(ref_c.size(), 1), gl(ref_c.size(), 1);
        u.data = rh.data();
        u.data_lo = rl.data();
        ref().gemm_u8s8(g2, p, u);
        u.data = gh.data();
        u.data_lo = gl.data();
        simd().gemm_u8s8(g2, p, u);
        ASSERT_EQ(rh, gh) << m << "x" << n << " taps " << kept.size();
        ASSERT_EQ(rl, gl) << m << "x" << n << " taps " << kept.size();
      }
    }
}

// The activation quantisers are exact (same bytes on every ISA): ragged
// lengths, NaN, infinities and values far outside the range.
TEST_P(KernelsVsScalar, QuantisersAreExact) {
  std::mt19937 rng(47);
  std::uniform_real_distribution<float> u(-3.f, 5.f);
  for (std::size_t n : {1u, 7u, 16u, 17u, 63u, 200u}) {
    std::vector<float> x(n);
    for (auto& v : x) v = u(rng);
    x[0] = NAN;
    if (n > 2) x[1] = INFINITY, x[2] = -1e30f;
    std::vector<uint8_t> a(n), b(n), ah(n), al(n), bh(n), bl(n);
    ref().quantize_u8(x.data(), a.data(), n, 127.f / 8.f, 48);
    simd().quantize_u8(x.data(), b.data(), n, 127.f / 8.f, 48);
    ASSERT_EQ(a, b) << n;
    ASSERT_EQ(a[0], 0) << "NaN quantises to 0";
    ref().quantize2_u8(x.data(), ah.data(), al.data(), n, 8.f / 127.f, 48);
    simd().quantize2_u8(x.data(), bh.data(), bl.data(), n, 8.f / 127.f, 48);
    ASSERT_EQ(ah, bh) << n;
    ASSERT_EQ(al, bl) << n;
    // Inside the range two digits reconstruct to within half a low step.
    const float s = 8.f / 127.f;
    for (std::size_t i = 3; i < n; ++i) {
      const float back = s * (static_cast<float>(ah[i]) - 48.f) + s / 127.f * (static_cast<float>(al[i]) - 64.f);
      ASSERT_NEAR(back, x[i], 0.5f * s / 127.f * 1.01f) << x[i];
    }
  }
}

// The row-block kernels (a raster's ink rectangles): each row as quantize_u8,
// zero or the fill value, every ISA the scalar twin's bytes, and nothing
// outside the block (between rows, past the last column) written.
TEST_P(KernelsVsScalar, RowBlocksQuantiseZeroAndFillOnlyTheirBlock) {
  std::mt19937 rng(53);
  std::uniform_real_distribution<float> u(-0.5f, 1.5f);
  constexpr std::size_t kStride = 70, kRows = 12;
  for (auto [rows, cols] : {std::pair{1, 1}, {3, 9}, {12, 16}, {5, 17}, {7, 33}, {2, 70}, {0, 5}, {4, 0}}) {
    std::vector<float> x(kStride * kRows);
    for (auto& v : x) v = u(rng);
    x[kStride + 1] = NAN;
    const std::size_t at = cols < 70 ? 1 : 0;
    std::vector<uint8_t> qa(x.size(), 200), qb(x.size(), 200);
    ref().quantize_u8_rows(x.data() + at, qa.data() + at, kStride, rows, cols, 127.f, 3);
    simd().quantize_u8_rows(x.data() + at, qb.data() + at, kStride, rows, cols, 127.f, 3);
    ASSERT_EQ(qa, qb) << rows << " x " << cols;
    std::vector<float> za(x), zb(x);
    ref().zero_rows(za.data() + at, kStride, rows, cols);
    simd().zero_rows(zb.data() + at, kStride, rows, cols);
    ASSERT_EQ(0, std::memcmp(za.data(), zb.data(), za.size() * sizeof(float))) << rows << " x " << cols;
    std::vector<uint8_t> fa(x.size(), 9), fb(x.size(), 9);
    ref().fill_rows_u8(fa.data() + at, kStride, rows, cols, 77);
    simd().fill_rows_u8(fb.data() + at, kStride, rows, cols, 77);
    ASSERT_EQ(fa, fb) << rows << " x " << cols;
    for (std::size_t i = 0; i < x.size(); ++i) {
      const std::size_t r = i / kStride, c = i % kStride;
      const bool inside = i >= at && r < static_cast<std::size_t>(rows) && c >= at && c < at + static_cast<std::size_t>(cols);
      uint8_t want = 200;
      if (inside) ref().quantize_u8(&x[i], &want, 1, 127.f, 3);
      ASSERT_EQ(qb[i], want) << i;
      const float zero = 0.f;
      ASSERT_EQ(0, std::memcmp(&zb[i], inside ? &zero : &x[i], sizeof(float))) << i;  // bits: x holds a NaN
      ASSERT_EQ(fb[i], inside ? 77 : 9) << i;
    }
  }
}

// Planar to channels-last is a copy: every ISA gives the scalar twin's bytes,
// and the scalar twin puts plane c's pixel p at p * channels + c.
TEST_P(KernelsVsScalar, InterleaveIsAnExactTranspose) {
  std::mt19937 rng(53);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (const auto& [channels, pixels] : std::vector<std::pair<int, std::size_t>>{{1, 1}, {3, 7}, {8, 8}, {9, 17}, {25, 101}, {25, 224}}) {
    const std::size_t stride = pixels + 5;
    std::vector<float> planes(static_cast<std::size_t>(channels) * stride);
    for (auto& v : planes) v = u(rng);
    std::vector<float> a(static_cast<std::size_t>(channels) * pixels, NAN);
    ref().interleave(planes.data(), stride, channels, pixels, a.data());
    // Into a 32-byte aligned output (the non-temporal stores) and one 4 bytes past it.
    std::vector<float> store(a.size() + 16, NAN);
    float* aligned = store.data() + (32 - reinterpret_cast<std::uintptr_t>(store.data()) % 32) % 32 / sizeof(float);
    for (float* o : {aligned, aligned + 1}) {
      std::fill(o, o + a.size(), NAN);
      simd().interleave(planes.data(), stride, channels, pixels, o);
      ASSERT_EQ(std::memcmp(a.data(), o, a.size() * sizeof(float)), 0) << channels << " x " << pixels << ", offset " << (o - aligned);
    }
    for (std::size_t p = 0; p < pixels; ++p)
      for (int c = 0; c < channels; ++c)
        ASSERT_EQ(a[p * static_cast<std::size_t>(channels) + static_cast<std::size_t>(c)], planes[static_cast<std::size_t>(c) * stride + p]);
  }
}

// The patchify convolution of sparse rasters (MotionCNN training's stem) and
// its weight gradient: the SIMD kernels are their scalar twins' bytes, and both
// are the dense convolution of the rasters the blocks describe (sums in double).
TEST_P(KernelsVsScalar, PatchConvAndItsWeightGradientAreExact) {
  std::mt19937 rng(71);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  // (channels, k, out channels, grid): MotionCNN's stem (25 channels, 4 x 4, 16
  // out) on a small grid, a ragged output count, a 3 x 3 patch and a 9 x 9 one (kk > 16).
  for (const auto& [C, k, O, G] : std::vector<std::array<int, 4>>{{25, 4, 16, 9}, {5, 4, 24, 6}, {3, 3, 8, 5}, {2, 9, 20, 3}}) {
    const int kk = k * k, rasters = 3;
    const auto S = static_cast<std::size_t>(G * k);  // raster side
    std::vector<float> dense(static_cast<std::size_t>(rasters * C) * S * S, 0.f), patches;
    std::vector<PatchBlock> blocks(static_cast<std::size_t>(rasters * C));
    for (int r = 0; r < rasters; ++r)
      for (int c = 0; c < C; ++c) {
        PatchBlock& b = blocks[static_cast<std::size_t>(r * C + c)];
        b.offset = patches.size();
        if ((r + c) % 4 == 3) continue;  // an empty block
        std::uniform_int_distribution<int> at(0, G - 1);
        b.i0 = at(rng), b.j0 = at(rng);
        b.i1 = std::uniform_int_distribution<int>(b.i0 + 1, G)(rng), b.j1 = std::uniform_int_distribution<int>(b.j0 + 1, G)(rng);
        float* plane = dense.data() + static_cast<std::size_t>(r * C + c) * S * S;
        for (int i = b.i0; i < b.i1; ++i)
          for (int j = b.j0; j < b.j1; ++j)
            for (int t = 0; t < kk; ++t) {
              const float v = u(rng);
              patches.push_back(v);
              plane[static_cast<std::size_t>(i * k + t / k) * S + static_cast<std::size_t>(j * k + t % k)] = v;
            }
      }
    std::vector<float> w(static_cast<std::size_t>(C * kk * O)), dout(static_cast<std::size_t>(rasters * G * G * O));
    for (auto& v : w) v = u(rng);
    for (auto& v : dout) v = u(rng);
    const auto at = [&](int r, int c, int y, int x) { return static_cast<double>(dense[(static_cast<std::size_t>(r * C + c) * S + static_cast<std::size_t>(y)) * S + static_cast<std::size_t>(x)]); };
    const std::size_t per = static_cast<std::size_t>(G * G * O);
    for (int r = 0; r < rasters; ++r) {
      std::vector<float> a(per, NAN), b(per, NAN);
      ref().patch_conv(patches.data(), blocks.data() + r * C, C, kk, w.data(), O, G, a.data());
      simd().patch_conv(patches.data(), blocks.data() + r * C, C, kk, w.data(), O, G, b.data());
      ASSERT_EQ(std::memcmp(a.data(), b.data(), per * sizeof(float)), 0) << C << " x " << k << " -> " << O << ", raster " << r;
      for (int i = 0; i < G; ++i)
        for (int j = 0; j < G; ++j)
          for (int o = 0; o < O; ++o) {
            double want = 0;
            for (int c = 0; c < C; ++c)
              for (int t = 0; t < kk; ++t) want += at(r, c, i * k + t / k, j * k + t % k) * w[static_cast<std::size_t>((c * kk + t) * O + o)];
            ASSERT_NEAR(a[static_cast<std::size_t>((i * G + j) * O + o)], want, 1e-4) << C << " x " << k << " -> " << O;
          }
    }
    // The weight gradient over all rasters, whole and as two ranges of channels.
    std::vector<float> ga(w.size(), NAN), gb(w.size(), NAN);
    ref().patch_conv_weight_grad(patches.data(), blocks.data(), rasters, C, 0, C, kk, dout.data(), O, G, ga.data());
    simd().patch_conv_weight_grad(patches.data(), blocks.data(), rasters, C, 0, C / 2, kk, dout.data(), O, G, gb.data());
    simd().patch_conv_weight_grad(patches.data(), blocks.data(), rasters, C, C / 2, C, kk, dout.data(), O, G, gb.data());
    ASSERT_EQ(std::memcmp(ga.data(), gb.data(), ga.size() * sizeof(float)), 0) << C << " x " << k << " -> " << O;
    for (int c = 0; c < C; ++c)
      for (int t = 0; t < kk; ++t)
        for (int o = 0; o < O; ++o) {
          double want = 0;
          for (int r = 0; r < rasters; ++r)
            for (int i = 0; i < G; ++i)
              for (int j = 0; j < G; ++j)
                want += at(r, c, i * k + t / k, j * k + t % k) * dout[static_cast<std::size_t>(((r * G + i) * G + j) * O + o)];
          ASSERT_NEAR(ga[static_cast<std::size_t>((c * kk + t) * O + o)], want, 1e-4) << C << " x " << k << " -> " << O;
        }
  }
}

TEST_P(KernelsVsScalar, LstmCellSoftmaxGatingAndAttention) {
  std::mt19937 rng(53);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  // The LSTM cell on MultiPath++'s 64 and the LSTM's 128 hidden units, and a ragged 37.
  for (int hidden : {37, 64, 128}) {
    const int count = 3;
    std::vector<float> g(static_cast<std::size_t>(count) * 4 * hidden), c0(static_cast<std::size_t>(count) * hidden);
    for (auto& v : g) v = 6.f * u(rng);
    for (auto& v : c0) v = 2.f * u(rng);
    std::vector<float> ca = c0, cb = c0, ha(c0.size()), hb(c0.size());
    ref().lstm_cell(g.data(), ca.data(), ha.data(), hidden, count);
    simd().lstm_cell(g.data(), cb.data(), hb.data(), hidden, count);
    for (std::size_t i = 0; i < ha.size(); ++i) {
      ASSERT_NEAR(ca[i], cb[i], kCellTolerance * 4) << hidden;
      ASSERT_NEAR(ha[i], hb[i], kCellTolerance) << hidden;
    }
  }
  // Training's cell, forward and backward, on the LSTM's 128 and a ragged 37, with
  // dh rows a wider matrix's (the decoder's [x | h] gradients) and c in place.
  for (int hidden : {37, 128}) {
    const int count = 3;
    const std::size_t H = static_cast<std::size_t>(hidden), n = count * H, dh_stride = H + 5;
    std::vector<float> pre(4 * n), c_prev(n), dh(count * dh_stride), dc(n);
    for (auto& v : pre) v = 6.f * u(rng);
    for (auto* v : {&c_prev, &dh, &dc})
      for (auto& x : *v) x = 2.f * u(rng);
    struct Out {
      std::vector<float> act, c, tc, h, d_act, dc;
    };
    const auto run = [&](const KernelTable& k) {
      Out o{pre, c_prev, std::vector<float>(n), std::vector<float>(n), std::vector<float>(4 * n), dc};
      k.lstm_train_cell(o.act.data(), o.c.data(), o.c.data(), o.tc.data(), o.h.data(), hidden, count);  // c in place
      k.lstm_train_cell_backward(o.act.data(), o.tc.data(), c_prev.data(), dh.data(), dh_stride, o.dc.data(), o.d_act.data(),
                                 o.dc.data(), hidden, count);
      return o;
    };
    const Out a = run(ref()), b = run(simd());
    for (std::size_t i = 0; i < n; ++i) {
      ASSERT_NEAR(a.c[i], b.c[i], kCellTolerance * 4) << hidden << " c " << i;
      ASSERT_NEAR(a.tc[i], b.tc[i], kCellTolerance) << hidden << " tanh c " << i;
      ASSERT_NEAR(a.h[i], b.h[i], kCellTolerance) << hidden << " h " << i;
      ASSERT_NEAR(a.dc[i], b.dc[i], kCellTolerance * 16) << hidden << " dc " << i;
      // The scalar twin against the formulas, from its own activations.
      const std::size_t s = i / H, j = i % H;
      const float* act = &a.act[4 * s * H];
      const float ig = act[j], fg = act[H + j], gg = act[2 * H + j], og = act[3 * H + j], tc = a.tc[i], dhj = dh[s * dh_stride + j];
      ASSERT_NEAR(ig, 1.f / (1.f + std::exp(-pre[4 * s * H + j])), 1e-6f);
      ASSERT_NEAR(gg, std::tanh(pre[4 * s * H + 2 * H + j]), 1e-6f);
      ASSERT_NEAR(a.c[i], fg * c_prev[i] + ig * gg, 1e-6f);
      const float dck = dc[i] + dhj * og * (1 - tc * tc);
      ASSERT_NEAR(a.dc[i], dck * fg, 1e-5f);
      ASSERT_NEAR(a.d_act[4 * s * H + H + j], dck * c_prev[i] * fg * (1 - fg), 1e-5f);
      ASSERT_NEAR(a.d_act[4 * s * H + 3 * H + j], dhj * tc * og * (1 - og), 1e-5f);
    }
    for (std::size_t i = 0; i < 4 * n; ++i) {
      ASSERT_NEAR(a.act[i], b.act[i], kCellTolerance) << hidden << " act " << i;
      ASSERT_NEAR(a.d_act[i], b.d_act[i], kCellTolerance * 16) << hidden << " d_act " << i;
    }
  }
  for (int n : {1, 6, 18, 33}) {
    std::vector<float> a(static_cast<std::size_t>(n)), b;
    for (auto& v : a) v = 20.f * u(rng);
    b = a;
    ref().softmax(a.data(), n);
    simd().softmax(b.data(), n);
    float sum = 0;
    for (int i = 0; i < n; ++i) {
      ASSERT_NEAR(a[i], b[i], kSoftmaxTolerance);
      sum += b[i];
    }
    ASSERT_NEAR(sum, 1.f, 1e-5f);
  }
  // Gating over a set of 16 agents with padding (d = 64 and a ragged 20): exact.
  for (int d : {20, 64}) {
    const int n = 16;
    std::vector<float> set(static_cast<std::size_t>(n) * d), gated(set.size()), gate(static_cast<std::size_t>(d)), ctx(gate.size());
    for (auto* v : {&set, &gated, &gate, &ctx})
      for (auto& x : *v) x = u(rng);
    std::vector<uint8_t> valid(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) valid[static_cast<std::size_t>(i)] = i % 3 != 2;
    auto s1 = set, s2 = set, g1 = gated, g2 = gated, c1 = ctx, c2 = ctx;
    ref().mcg_combine(s1.data(), g1.data(), gate.data(), d, n, valid.data(), c1.data());
    simd().mcg_combine(s2.data(), g2.data(), gate.data(), d, n, valid.data(), c2.data());
    ASSERT_EQ(s1, s2);
    ASSERT_EQ(g1, g2);
    ASSERT_EQ(c1, c2);
    ASSERT_EQ(s1[2 * static_cast<std::size_t>(d)], 0.f) << "padding is zeroed";
    // No valid element: the context is untouched.
    std::vector<uint8_t> none(static_cast<std::size_t>(n), 0);
    auto c3 = ctx;
    simd().mcg_combine(s2.data(), g2.data(), gate.data(), d, n, none.data(), c3.data());
    ASSERT_EQ(c3, ctx);
  }
  // One attention head as multipath_ens runs it: 6 queries over 18 keys of 16 values, strided rows.
  {
    const int nq = 6, nk = 18, dh = 16;
    const std::size_t ld = 64;
    std::vector<float> q(nq * ld), k(nk * ld), v(nk * ld), oa(nq * ld, 0.f), ob(nq * ld, 0.f);
    for (auto* t : {&q, &k, &v})
      for (auto& x : *t) x = 2.f * u(rng);
    ref().attention_head(q.data(), ld, nq, k.data(), ld, v.data(), ld, nk, dh, 0.25f, oa.data(), ld);
    simd().attention_head(q.data(), ld, nq, k.data(), ld, v.data(), ld, nk, dh, 0.25f, ob.data(), ld);
    for (std::size_t i = 0; i < oa.size(); ++i) ASSERT_NEAR(oa[i], ob[i], kAttentionTolerance) << i;
  }
}

TEST(Isa, VnniTableHasItsOwnInt8Gemm) {
  if (!isa_supported(Isa::kAvx512Vnni)) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  EXPECT_EQ(kernels_for(Isa::kAvx512Vnni).isa, Isa::kAvx512Vnni);
  EXPECT_NE(kernels_for(Isa::kAvx512Vnni).gemm_u8s8, kernels_for(Isa::kAvx512).gemm_u8s8);
  EXPECT_EQ(kernels_for(Isa::kAvx512Vnni).tile_segment, kernels_for(Isa::kAvx512).tile_segment);
}

INSTANTIATE_TEST_SUITE_P(EverySimdIsa, KernelsVsScalar, ::testing::ValuesIn(simd_isas()),
                         [](const auto& info) { return std::string(isa_name(info.param)); });
// On a CPU without AVX2 the suite above has no instance; this says so instead of staying silent.
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(KernelsVsScalar);
TEST(KernelsVsScalarCoverage, EverySimdIsaOfThisCpuIsCompared) {
  if (simd_isas().empty())
    GTEST_SKIP() << "this CPU has no AVX2: KernelsVsScalar (every SIMD kernel against its scalar twin) does not run";
  EXPECT_EQ(simd_isas().size() + 1, supported_isas().size());
}

TEST(Rng, NormalsHaveUnitMomentsAndUniformsStayInside) {
  constexpr int kN = 200000;
  double sum = 0, sum2 = 0;
  float lo = 1, hi = 0;
  for (int i = 0; i < kN; ++i) {
    const float z = rng::normal(1u, 2u, static_cast<uint32_t>(i));
    sum += z;
    sum2 += static_cast<double>(z) * z;
    const float u = rng::uniform(3u, 4u, static_cast<uint32_t>(i));
    lo = std::min(lo, u);
    hi = std::max(hi, u);
  }
  EXPECT_NEAR(sum / kN, 0.0, 0.01);
  EXPECT_NEAR(sum2 / kN, 1.0, 0.01);
  EXPECT_GT(lo, 0.f);
  EXPECT_LT(hi, 1.f);
  // Different keys give different streams.
  EXPECT_NE(rng::hash(1, 2, 0), rng::hash(1, 3, 0));
  EXPECT_NE(rng::hash(1, 2, 0), rng::hash(2, 2, 0));
}

TEST(Isa, ForcedChoiceIsReallyActive) {
  const Isa before = active_isa();
  for (Isa isa : supported_isas()) {
    set_active_isa(isa);
    EXPECT_EQ(active_isa(), isa);
    // The active table is that ISA's own, down to its GEMM (VNNI's differs from AVX-512's).
    EXPECT_EQ(kernels().isa, isa);
    EXPECT_EQ(kernels().gemm_u8s8, kernels_for(isa).gemm_u8s8);
    EXPECT_EQ(kernels().to_frame, kernels_for(isa).to_frame);
  }
  set_active_isa(before);
  EXPECT_TRUE(isa_supported(Isa::kScalar));
}

}  // namespace
}  // namespace trajrobust::kernels
