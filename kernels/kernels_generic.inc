// The SIMD kernels, written once against a vector type V (VF for floats, VI
// for uint32 lanes) and compiled per ISA by kernels_<isa>.cpp, which includes
// this file inside its target region and namespace. Each matches its twin in
// kernels_scalar.cpp up to the tolerances named in tests/test_kernels.cpp.

namespace {

using F = VF;
using I = VI;
constexpr int kW = F::N;

// Runs body(i, lanes) over [0, n) in full vectors, then one masked tail.
template <class Body>
inline void for_lanes(std::size_t n, Body body) {
  std::size_t i = 0;
  for (; i + kW <= n; i += kW) body(i, kW);
  if (i < n) body(i, static_cast<int>(n - i));
}

inline F load(const float* p, int lanes) { return lanes == kW ? F::load(p) : F::load(p, lanes); }
inline void store(F v, float* p, int lanes) {
  if (lanes == kW) v.store(p);
  else v.store(p, lanes);
}

void to_frame(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f) {
  const F c = F::set1(f.cos_h), s = F::set1(f.sin_h), x0 = F::set1(f.x0), y0 = F::set1(f.y0);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F dx = load(x + i, lanes) - x0, dy = load(y + i, lanes) - y0;
    store(fma(c, dx, s * dy), ox + i, lanes);
    store(fnma(s, dx, c * dy), oy + i, lanes);
  });
}

void from_frame(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f) {
  const F c = F::set1(f.cos_h), s = F::set1(f.sin_h), x0 = F::set1(f.x0), y0 = F::set1(f.y0);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F px = load(x + i, lanes), py = load(y + i, lanes);
    store(x0 + fnma(s, py, c * px), ox + i, lanes);
    store(y0 + fma(s, px, c * py), oy + i, lanes);
  });
}

void rotate(const float* x, const float* y, float* ox, float* oy, std::size_t n, float cos_a, float sin_a) {
  const F c = F::set1(cos_a), s = F::set1(sin_a);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F px = load(x + i, lanes), py = load(y + i, lanes);
    store(fnma(s, py, c * px), ox + i, lanes);
    store(fma(s, px, c * py), oy + i, lanes);
  });
}

void cv_extrapolate(float x0, float y0, float vx, float vy, float t0, float dt, float* ox, float* oy, std::size_t n) {
  const F px = F::set1(x0), py = F::set1(y0), ux = F::set1(vx), uy = F::set1(vy), step = F::set1(dt), start = F::set1(t0);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F t = fma(I::iota(static_cast<uint32_t>(i)).to_float(), step, start);
    store(fma(t, ux, px), ox + i, lanes);
    store(fma(t, uy, py), oy + i, lanes);
  });
}

void distances(const float* ax, const float* ay, const float* bx, const float* by, float* d, std::size_t n) {
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F dx = load(ax + i, lanes) - load(bx + i, lanes), dy = load(ay + i, lanes) - load(by + i, lanes);
    store(sqrt(fma(dx, dx, dy * dy)), d + i, lanes);
  });
}

float masked_sum(const float* v, const uint8_t* mask, std::size_t n) {
  F acc = F::set1(0.f);
  for_lanes(n, [&](std::size_t i, int lanes) { acc = fma(load(v + i, lanes), F::load_flags(mask + i, lanes), acc); });
  return acc.sum();
}

// rng_spec.h's hash, lane by lane.
inline I hash(I counter, I key_lo, I key_hi) {
  I h = counter * I::set1(rng::kGolden) + key_lo;
  h = h ^ h.shr(16);
  h = h * I::set1(rng::kMix1);
  h = h ^ h.shr(13);
  h = h * I::set1(rng::kMix2);
  h = h ^ h.shr(16);
  h = h ^ key_hi;
  h = h * I::set1(rng::kMix3);
  h = h ^ h.shr(15);
  h = h * I::set1(rng::kMix4);
  h = h ^ h.shr(16);
  return h;
}

inline F uniform(I counter, I key_lo, I key_hi) {
  return (hash(counter, key_lo, key_hi).shr(8).to_float() + F::set1(0.5f)) * F::set1(rng::kUnit);
}

// Natural log for x in (0, 1]: exponent split plus a degree-9 polynomial on
// [sqrt(1/2), sqrt(2)) (Cephes logf's coefficients), ~1 ulp.
inline F log_unit(F x) {
  const I bits = I::from_bits(x);
  F e = bits.shr(23).sub(I::set1(126)).to_float();
  F m = ((bits & I::set1(0x807FFFFFu)) | I::set1(0x3F000000u)).as_float();  // mantissa in [0.5, 1)
  const F sqrt_half = F::set1(0.707106781186547524f), one = F::set1(1.f);
  e = select_lt(m, sqrt_half, e - one, e);
  m = select_lt(m, sqrt_half, m + m - one, m - one);
  const F z = m * m;
  F y = F::set1(7.0376836292e-2f);
#pragma GCC unroll 16  // Horner's steps in line (as a loop, a counted loop of broadcast loads)
  for (float c : {-1.1514610310e-1f, 1.1676998740e-1f, -1.2420140846e-1f, 1.4249322787e-1f, -1.6668057665e-1f,
                  2.0000714765e-1f, -2.4999993993e-1f, 3.3333331174e-1f})
    y = fma(y, m, F::set1(c));
  y = y * m * z;
  y = fma(e, F::set1(-2.12194440e-4f), y);
  y = fma(z, F::set1(-0.5f), y);
  return fma(e, F::set1(0.693359375f), m + y);
}

// cos(2 pi u) for any u: reduce to t in [-1/4, 1/4] with cos(2 pi u) = -sin(2 pi t),
// then an odd Taylor polynomial to x^11 (error < 1e-7 on [-pi/2, pi/2]).
inline F cos_two_pi(F u) {
  const F a = abs(u - round_nearest(u));
  const F x = (a - F::set1(0.25f)) * F::set1(rng::kTwoPi);
  const F x2 = x * x;
  F p = F::set1(-1.f / 39916800.f);
#pragma GCC unroll 16  // Horner's steps in line (as a loop, a counted loop of broadcast loads)
  for (float c : {1.f / 362880.f, -1.f / 5040.f, 1.f / 120.f, -1.f / 6.f}) p = fma(p, x2, F::set1(c));
  const F sin_x = fma(p * x2, x, x);
  return F::set1(0.f) - sin_x;
}

inline F normal(I index, I key_lo, I key_hi) {
  const I twice = index + index;
  const F u1 = uniform(twice, key_lo, key_hi), u2 = uniform(twice + I::set1(1), key_lo, key_hi);
  return sqrt(log_unit(u1) * F::set1(-2.f)) * cos_two_pi(u2);
}

void add_gaussian(float* v, const uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float sigma) {
  const I lo = I::set1(key.lo), hi = I::set1(key.hi);
  const F s = F::set1(sigma);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F z = normal(I::iota(counter0 + static_cast<uint32_t>(i)), lo, hi);
    store(fma(s * F::load_flags(mask + i, lanes), z, load(v + i, lanes)), v + i, lanes);
  });
}

void dropout(uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float p) {
  const I lo = I::set1(key.lo), hi = I::set1(key.hi);
  alignas(64) float u[kW];
  for_lanes(n, [&](std::size_t i, int lanes) {
    uniform(I::iota(counter0 + static_cast<uint32_t>(i)), lo, hi).store(u);
    for (int k = 0; k < lanes; ++k)
      if (u[k] < p) mask[i + k] = 0;
  });
}

PixelRect draw_box(float* channel, int size, const BoxPx& b) {
  const PixelRect r = box_pixel_rect(b, size);
  const F ux = F::set1(b.ux), uy = F::set1(b.uy), hl = F::set1(b.half_length), hw = F::set1(b.half_width);
  const F zero = F::set1(0.f), half = F::set1(0.5f), one = F::set1(1.f);
  for (int row = r.r0; row < r.r1; ++row) {
    const F dy = F::set1(static_cast<float>(row) - b.cy);
    float* line = channel + static_cast<std::size_t>(row) * size;
    for_lanes(static_cast<std::size_t>(r.width()), [&](std::size_t i, int lanes) {
      const int c = r.c0 + static_cast<int>(i);
      const F dx = I::iota(static_cast<uint32_t>(c)).to_float() - F::set1(b.cx);
      // Box frame: along = u . d, across = u x d; distances to the box's sides.
      const F qx = abs(fma(ux, dx, uy * dy)) - hl, qy = abs(fnma(uy, dx, ux * dy)) - hw;
      const F ox = max(qx, zero), oy = max(qy, zero);
      const F sd = sqrt(fma(ox, ox, oy * oy)) + min(max(qx, qy), zero);
      const F cov = min(max(half - sd, zero), one);
      store(max(load(line + c, lanes), cov), line + c, lanes);
    });
  }
  return r;
}

void tile_segment(float* tile, int row0, int row1, float x0, float y0, float x1, float y1, float half_width) {
  const float dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
  const F vdx = F::set1(dx), vdy = F::set1(dy), inv = F::set1(len2 > 0.f ? 1.f / len2 : 0.f);
  const F zero = F::set1(0.f), one = F::set1(1.f), reach = F::set1(half_width + 0.5f), vx0 = F::set1(x0);
  for (int row = row0; row < row1; ++row) {
    const F ay = F::set1(static_cast<float>(row) - y0);
    float* line = tile + static_cast<std::size_t>(row) * kTile;
    for_lanes(kTile, [&](std::size_t i, int lanes) {
      const F ax = I::iota(static_cast<uint32_t>(i)).to_float() - vx0;
      const F t = min(max(fma(ax, vdx, ay * vdy) * inv, zero), one);
      const F ex = fnma(t, vdx, ax), ey = fnma(t, vdy, ay);
      const F cov = min(max(reach - sqrt(fma(ex, ex, ey * ey)), zero), one);
      store(max(load(line + i, lanes), cov), line + i, lanes);
    });
  }
}

// A scalar product as computed (vec_*.h: unfused), in these FMA-enabled regions.
inline float unfused(float a) {
  __asm__("" : "+x"(a));
  return a;
}

// Each product goes through unfused: the baseline build's road::segment_distance2
// has no FMA to fuse with, and the bins must be its bins.
void tile_reach(float x0, float y0, float x1, float y1, float reach2, int tx0, int tx1, int ty0, int ty1, uint32_t* masks) {
  const float dx = x1 - x0, dy = y1 - y0, len2 = unfused(dx * dx) + unfused(dy * dy);
  const F vdx = F::set1(dx), vdy = F::set1(dy), vlen2 = F::set1(len2), zero = F::set1(0.f), one = F::set1(1.f), r2 = F::set1(reach2);
  const F centre = F::set1(0.5f * (kTile - 1)), vx0 = F::set1(x0);
  const auto n = static_cast<std::size_t>(tx1 - tx0 + 1);
  for (int ty = ty0; ty <= ty1; ++ty) {
    const float ay = (static_cast<float>(ty * kTile) + 0.5f * (kTile - 1)) - y0;
    const F vay = F::set1(ay), aydy = F::set1(unfused(ay * dy));
    uint32_t m = 0;
    for_lanes(n, [&](std::size_t i, int lanes) {
      const F ax = (I::iota(static_cast<uint32_t>(tx0) + static_cast<uint32_t>(i)).shl(4).to_float() + centre) - vx0;
      F u = zero;
      if (len2 > 0.f) {  // std::clamp(v, 0, 1): v < 0 ? 0 : 1 < v ? 1 : v
        const F v = (unfused(ax * vdx) + aydy) / vlen2;
        u = select_lt(v, zero, zero, select_lt(one, v, one, v));
      }
      const F ex = ax - unfused(u * vdx), ey = vay - unfused(u * vdy);
      const F d2 = unfused(ex * ex) + unfused(ey * ey);
      m |= (le_bits(d2, r2) & ((1u << lanes) - 1u)) << (static_cast<unsigned>(tx0) + static_cast<unsigned>(i));
    });
    masks[ty - ty0] = m;
  }
}

void tile_composite(float* rgb, std::size_t plane, std::size_t stride, const float* cov, const float* colour, int row0, int row1) {
  for (int c = 0; c < 3; ++c) {
    const F col = F::set1(colour[c]);
    for (int r = row0; r < row1; ++r) {
      float* p = rgb + c * plane + static_cast<std::size_t>(r) * stride;
      const float* q = cov + static_cast<std::size_t>(r) * kTile;
      for_lanes(kTile, [&](std::size_t i, int lanes) {
        const F v = load(p + i, lanes);
        store(fma(col - v, load(q + i, lanes), v), p + i, lanes);
      });
    }
  }
}

void quantize_u8(const float* x, uint8_t* q, std::size_t n, float inv_scale, int32_t zero) {
  const F inv = F::set1(inv_scale);
  const I z = I::set1(static_cast<uint32_t>(zero)), nan = I::set1(0x80000000u);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const I v = I::convert(load(x + i, lanes) * inv);
    // INT32_MIN (NaN, overflow) must not wrap when the zero point is added.
    const I r = (v + z).clamp_signed(0, kMaxActivation);
    I::select_eq(v, nan, I::set1(0), r).store_u8(q + i, lanes);
  });
}

void quantize_u8_rows(const float* x, uint8_t* q, std::size_t stride, int rows, int cols, float inv_scale, int32_t zero) {
  for (int r = 0; r < rows; ++r) quantize_u8(x + r * stride, q + r * stride, static_cast<std::size_t>(cols), inv_scale, zero);
}

void zero_rows(float* p, std::size_t stride, int rows, int cols) {
  const F z = F::set1(0.f);
  for (int r = 0; r < rows; ++r, p += stride) for_lanes(static_cast<std::size_t>(cols), [&](std::size_t i, int lanes) { store(z, p + i, lanes); });
}

void fill_rows_u8(uint8_t* p, std::size_t stride, int rows, int cols, uint8_t v) {
  const I fill = I::set1(v);
  for (int r = 0; r < rows; ++r, p += stride)
    for_lanes(static_cast<std::size_t>(cols), [&](std::size_t i, int lanes) { fill.store_u8(p + i, lanes); });
}

void quantize2_u8(const float* x, uint8_t* hi, uint8_t* lo, std::size_t n, float scale, int32_t zero) {
  const F inv = F::set1(1.f / scale), inv_lo = F::set1(127.f / scale), neg_s = F::set1(-scale);
  const I z = I::set1(static_cast<uint32_t>(zero)), mid = I::set1(64), nan = I::set1(0x80000000u), none = I::set1(0);
  for_lanes(n, [&](std::size_t i, int lanes) {
    const F xv = load(x + i, lanes);
    const I v = I::convert(xv * inv);
    const I h = I::select_eq(v, nan, none, (v + z).clamp_signed(0, kMaxActivation));
    const F r = fma(neg_s, h.sub(z).to_float(), xv);
    const I l = I::convert(r * inv_lo);
    h.store_u8(hi + i, lanes);
    I::select_eq(l, nan, none, (l + mid).clamp_signed(0, kMaxActivation)).store_u8(lo + i, lanes);
  });
}

// e^x: Cody-Waite reduction x = n ln2 + r, Cephes expf's polynomial on r,
// 2^n through the exponent bits; inputs clamped to [-87.3, 88.3] (~2 ulp).
inline F exp_poly(F x) {
  x = min(max(x, F::set1(-87.3f)), F::set1(88.3f));
  const F n = round_nearest(x * F::set1(1.44269504088896341f));
  F r = fnma(n, F::set1(0.693359375f), x);
  r = fnma(n, F::set1(-2.12194440e-4f), r);
  F p = F::set1(1.9875691500e-4f);
#pragma GCC unroll 16  // Horner's steps in line (as a loop, a counted loop of broadcast loads)
  for (float c : {1.3981999507e-3f, 8.3334519073e-3f, 4.1665795894e-2f, 1.6666665459e-1f, 5.0000001201e-1f}) p = fma(p, r, F::set1(c));
  p = fma(p, r * r, r + F::set1(1.f));
  const I e = (I::convert(n) + I::set1(127)).shl(23);
  return p * e.as_float();
}
inline F sigmoid(F x) { return reciprocal(F::set1(1.f) + exp_poly(F::set1(0.f) - x)); }
inline F tanh_poly(F x) { return fnma(F::set1(2.f), reciprocal(exp_poly(x + x) + F::set1(1.f)), F::set1(1.f)); }

void lstm_cell(const float* gates, float* c, float* h, int hidden, int count) {
  for (int s = 0; s < count; ++s) {
    const float* g = gates + static_cast<std::size_t>(s) * 4 * hidden;
    float* cs = c + static_cast<std::size_t>(s) * hidden;
    float* hs = h + static_cast<std::size_t>(s) * hidden;
    for_lanes(static_cast<std::size_t>(hidden), [&](std::size_t j, int lanes) {
      const F i = sigmoid(load(g + j, lanes)), f = sigmoid(load(g + hidden + j, lanes));
      const F gg = tanh_poly(load(g + 2 * hidden + j, lanes)), o = sigmoid(load(g + 3 * hidden + j, lanes));
      const F cn = fma(f, load(cs + j, lanes), i * gg);
      store(cn, cs + j, lanes);
      store(o * tanh_poly(cn), hs + j, lanes);
    });
  }
}

void lstm_train_cell(float* act, const float* c_prev, float* c, float* tanh_c, float* h, int hidden, int count) {
  const auto H = static_cast<std::size_t>(hidden);
  for (int s = 0; s < count; ++s) {
    const std::size_t row = static_cast<std::size_t>(s) * H;
    float* a = act + 4 * row;
    for_lanes(H, [&](std::size_t j, int lanes) {
      const F i = sigmoid(load(a + j, lanes)), f = sigmoid(load(a + H + j, lanes));
      const F g = tanh_poly(load(a + 2 * H + j, lanes)), o = sigmoid(load(a + 3 * H + j, lanes));
      store(i, a + j, lanes);
      store(f, a + H + j, lanes);
      store(g, a + 2 * H + j, lanes);
      store(o, a + 3 * H + j, lanes);
      const F cn = fma(f, load(c_prev + row + j, lanes), i * g), tc = tanh_poly(cn);
      store(cn, c + row + j, lanes);
      store(tc, tanh_c + row + j, lanes);
      store(o * tc, h + row + j, lanes);
    });
  }
}

void lstm_train_cell_backward(const float* act, const float* tanh_c, const float* c_prev, const float* dh, std::size_t dh_stride,
                              const float* dc, float* d_act, float* dc_prev, int hidden, int count) {
  const auto H = static_cast<std::size_t>(hidden);
  const F one = F::set1(1.f);
  for (int s = 0; s < count; ++s) {
    const std::size_t row = static_cast<std::size_t>(s) * H;
    const float* a = act + 4 * row;
    const float* dhs = dh + static_cast<std::size_t>(s) * dh_stride;
    float* d = d_act + 4 * row;
    for_lanes(H, [&](std::size_t j, int lanes) {
      const F i = load(a + j, lanes), f = load(a + H + j, lanes), g = load(a + 2 * H + j, lanes), o = load(a + 3 * H + j, lanes);
      const F tc = load(tanh_c + row + j, lanes), dhj = load(dhs + j, lanes);
      const F dck = load(dc + row + j, lanes) + dhj * o * (one - tc * tc);
      store(dck * g * (i * (one - i)), d + j, lanes);
      store(dck * load(c_prev + row + j, lanes) * (f * (one - f)), d + H + j, lanes);
      store(dck * i * (one - g * g), d + 2 * H + j, lanes);
      store(dhj * tc * (o * (one - o)), d + 3 * H + j, lanes);
      store(dck * f, dc_prev + row + j, lanes);
    });
  }
}

void softmax(float* x, int n) {
  if (n <= 0) return;
  F mx = F::set1(-INFINITY);
  float tail_max = -INFINITY;
  for_lanes(static_cast<std::size_t>(n), [&](std::size_t i, int lanes) {
    if (lanes == kW) mx = max(mx, F::load(x + i));
    else
      for (int l = 0; l < lanes; ++l) tail_max = std::max(tail_max, x[i + static_cast<std::size_t>(l)]);
  });
  const F m = F::set1(std::max(max_of(mx), tail_max));
  F sum = F::set1(0.f);
  for_lanes(static_cast<std::size_t>(n), [&](std::size_t i, int lanes) {
    const F e = exp_poly(load(x + i, lanes) - m);
    store(e, x + i, lanes);
    sum = sum + (lanes == kW ? e : F::load(x + i, lanes));
  });
  const F inv = F::set1(1.f / sum.sum());
  for_lanes(static_cast<std::size_t>(n), [&](std::size_t i, int lanes) { store(load(x + i, lanes) * inv, x + i, lanes); });
}

void mcg_combine(float* set, float* gated, const float* gate, int d, int n, const uint8_t* valid, float* context) {
  for_lanes(static_cast<std::size_t>(d), [&](std::size_t j, int lanes) {
    const F g = load(gate + j, lanes);
    F pooled = F::set1(0.f);
    bool any = false;
    for (int i = 0; i < n; ++i) {
      float* gi = gated + static_cast<std::size_t>(i) * d + j;
      float* si = set + static_cast<std::size_t>(i) * d + j;
      const F x = load(gi, lanes) * g;
      store(x, gi, lanes);
      if (valid[i]) {
        pooled = any ? max(pooled, x) : x;
        any = true;
        store(load(si, lanes) + x, si, lanes);
      } else {
        store(F::set1(0.f), si, lanes);
      }
    }
    if (any) store(load(context + j, lanes) + pooled, context + j, lanes);
  });
}

void attention_head(const float* q, std::size_t ldq, int nq, const float* k, std::size_t ldk, const float* v, std::size_t ldv, int nk,
                    int dh, float scale, float* out, std::size_t ldo) {
  float s[kMaxAttentionKeys];
  for (int i = 0; i < nq; ++i) {
    for (int j = 0; j < nk; ++j) {
      F acc = F::set1(0.f);
      for_lanes(static_cast<std::size_t>(dh), [&](std::size_t t, int lanes) { acc = fma(load(q + i * ldq + t, lanes), load(k + j * ldk + t, lanes), acc); });
      s[j] = acc.sum() * scale;
    }
    softmax(s, nk);
    for_lanes(static_cast<std::size_t>(dh), [&](std::size_t t, int lanes) {
      F acc = F::set1(0.f);
      for (int j = 0; j < nk; ++j) acc = fma(F::set1(s[j]), load(v + j * ldv + t, lanes), acc);
      store(acc, out + i * ldo + t, lanes);
    });
  }
}

// Eight channels of eight pixels at a time, transposed in AVX2 registers (both
// SIMD targets have them): rows r[k] = channel c + k become r[j] = pixel p + j.
inline void transpose8(__m256* r) {
  const __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpackhi_ps(r[0], r[1]);
  const __m256 t2 = _mm256_unpacklo_ps(r[2], r[3]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
  const __m256 t4 = _mm256_unpacklo_ps(r[4], r[5]), t5 = _mm256_unpackhi_ps(r[4], r[5]);
  const __m256 t6 = _mm256_unpacklo_ps(r[6], r[7]), t7 = _mm256_unpackhi_ps(r[6], r[7]);
  const __m256 s0 = _mm256_shuffle_ps(t0, t2, 0x44), s1 = _mm256_shuffle_ps(t0, t2, 0xEE);
  const __m256 s2 = _mm256_shuffle_ps(t1, t3, 0x44), s3 = _mm256_shuffle_ps(t1, t3, 0xEE);
  const __m256 s4 = _mm256_shuffle_ps(t4, t6, 0x44), s5 = _mm256_shuffle_ps(t4, t6, 0xEE);
  const __m256 s6 = _mm256_shuffle_ps(t5, t7, 0x44), s7 = _mm256_shuffle_ps(t5, t7, 0xEE);
  r[0] = _mm256_permute2f128_ps(s0, s4, 0x20);
  r[1] = _mm256_permute2f128_ps(s1, s5, 0x20);
  r[2] = _mm256_permute2f128_ps(s2, s6, 0x20);
  r[3] = _mm256_permute2f128_ps(s3, s7, 0x20);
  r[4] = _mm256_permute2f128_ps(s0, s4, 0x31);
  r[5] = _mm256_permute2f128_ps(s1, s5, 0x31);
  r[6] = _mm256_permute2f128_ps(s2, s6, 0x31);
  r[7] = _mm256_permute2f128_ps(s3, s7, 0x31);
}

// Eight pixels' channels, [8][n] from n planes at p, into dst (row j at j * n).
inline void interleave8(const float* planes, std::size_t plane_stride, std::size_t n, std::size_t p, float* dst) {
  std::size_t c = 0;
  for (; c + 8 <= n; c += 8) {
    __m256 r[8];
    for (std::size_t k = 0; k < 8; ++k) r[k] = _mm256_loadu_ps(planes + (c + k) * plane_stride + p);
    transpose8(r);
    for (std::size_t j = 0; j < 8; ++j) _mm256_storeu_ps(dst + j * n + c, r[j]);
  }
  for (; c < n; ++c)
    for (std::size_t j = 0; j < 8; ++j) dst[j * n + c] = planes[c * plane_stride + p + j];
}

void interleave(const float* planes, std::size_t plane_stride, int channels, std::size_t pixels, float* out) {
  const auto n = static_cast<std::size_t>(channels);
  std::size_t p = 0;
  // Eight pixels are 8 n floats, a whole number of 32-byte vectors: with a
  // 32-byte aligned output they go out as non-temporal stores from a buffer in
  // L1. A raster is 5 MB and a training minibatch 32 of them, far beyond the
  // caches, so ordinary stores would first read every output line in.
  constexpr std::size_t kMaxStreamed = 64;
  if (reinterpret_cast<std::uintptr_t>(out) % 32 == 0 && n <= kMaxStreamed && pixels >= 64) {
    alignas(32) float buf[8 * kMaxStreamed];
    for (; p + 8 <= pixels; p += 8) {
      interleave8(planes, plane_stride, n, p, buf);
      float* dst = out + p * n;
      for (std::size_t i = 0; i < 8 * n; i += 8) _mm256_stream_ps(dst + i, _mm256_load_ps(buf + i));
    }
    _mm_sfence();
  }
  for (; p + 8 <= pixels; p += 8) interleave8(planes, plane_stride, n, p, out + p * n);
  for (; p < pixels; ++p)
    for (std::size_t c = 0; c < n; ++c) out[p * n + c] = planes[c * plane_stride + p];
}

// Each patch adds to its output pixel's out_channels sums, a vector of output
// channels at a time: the weights of a channel stay in L1 across its patches.
void patch_conv(const float* patches, const PatchBlock* blocks, int channels, int kk, const float* w, int out_channels, int grid,
                float* out) {
  const auto O = static_cast<std::size_t>(out_channels), G = static_cast<std::size_t>(grid), K = static_cast<std::size_t>(kk);
  std::fill(out, out + G * G * O, 0.f);
  for (int c = 0; c < channels; ++c) {
    const PatchBlock& b = blocks[c];
    const float* p = patches + b.offset;
    const float* wc = w + static_cast<std::size_t>(c) * K * O;
    for (int i = b.i0; i < b.i1; ++i)
      for (int j = b.j0; j < b.j1; ++j, p += K) {
        float* o = out + (static_cast<std::size_t>(i) * G + static_cast<std::size_t>(j)) * O;
        for_lanes(O, [&](std::size_t n, int lanes) {
          F acc = load(o + n, lanes);
          for (std::size_t t = 0; t < K; ++t) acc = fma(F::set1(p[t]), load(wc + t * O + n, lanes), acc);
          store(acc, o + n, lanes);
        });
      }
  }
}

// One channel's gradient, a vector of output channels and up to 16 of the
// patch's values at a time, the sums in registers across every raster's patches.
template <int kFixedK>
void patch_grad_channel(const float* patches, const PatchBlock* blocks, int rasters, int channels, int c, std::size_t K,
                        const float* dout, std::size_t O, std::size_t G, float* dw) {
  constexpr std::size_t kAcc = 16;
  if (kFixedK > 0) K = kFixedK;
  for_lanes(O, [&](std::size_t n, int lanes) {
    for (std::size_t t0 = 0; t0 < K; t0 += kAcc) {
      const std::size_t nt = kFixedK > 0 ? kAcc : std::min(kAcc, K - t0);
      F acc[kAcc];
      for (std::size_t t = 0; t < kAcc; ++t) acc[t] = F::set1(0.f);
      for (int r = 0; r < rasters; ++r) {
        const PatchBlock& b = blocks[static_cast<std::size_t>(r) * static_cast<std::size_t>(channels) + static_cast<std::size_t>(c)];
        const float* p = patches + b.offset + t0;
        for (int i = b.i0; i < b.i1; ++i) {
          const float* g = dout + ((static_cast<std::size_t>(r) * G + static_cast<std::size_t>(i)) * G + static_cast<std::size_t>(b.j0)) * O + n;
          for (int j = b.j0; j < b.j1; ++j, p += K, g += O) {
            const F d = load(g, lanes);
            for (std::size_t t = 0; t < nt; ++t) acc[t] = fma(F::set1(p[t]), d, acc[t]);
          }
        }
      }
      for (std::size_t t = 0; t < nt; ++t) store(acc[t], dw + (static_cast<std::size_t>(c) * K + t0 + t) * O + n, lanes);
    }
  });
}

void patch_conv_weight_grad(const float* patches, const PatchBlock* blocks, int rasters, int channels, int c0, int c1, int kk,
                            const float* dout, int out_channels, int grid, float* dw) {
  const auto O = static_cast<std::size_t>(out_channels), G = static_cast<std::size_t>(grid), K = static_cast<std::size_t>(kk);
  for (int c = c0; c < c1; ++c) {
    if (K == 16)  // MotionCNN's 4 x 4 stem: 16 sums held in registers
      patch_grad_channel<16>(patches, blocks, rasters, channels, c, K, dout, O, G, dw);
    else
      patch_grad_channel<0>(patches, blocks, rasters, channels, c, K, dout, O, G, dw);
  }
}

}  // namespace

const KernelTable kTable = {THIS_ISA, to_frame,   from_frame,   rotate, cv_extrapolate,
                            distances, masked_sum, add_gaussian, dropout, draw_box, tile_segment, tile_reach, tile_composite,
                            GEMM_U8S8, quantize_u8, quantize2_u8, quantize_u8_rows, zero_rows, fill_rows_u8, lstm_cell, lstm_train_cell, lstm_train_cell_backward, softmax, mcg_combine, attention_head,
                            interleave, patch_conv, patch_conv_weight_grad};
