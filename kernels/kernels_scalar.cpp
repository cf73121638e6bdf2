// The scalar reference twins: plain loops, the definition every SIMD kernel
// is tested against, and the kernels used where no SIMD level is available.
#include <algorithm>
#include <cmath>

#include "kernels/kernels_impl.h"
#include "kernels/rng_spec.h"

namespace trajrobust::kernels::scalar {

namespace {

void to_frame(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f) {
  for (std::size_t i = 0; i < n; ++i) {
    const float dx = x[i] - f.x0, dy = y[i] - f.y0;
    ox[i] = f.cos_h * dx + f.sin_h * dy;
    oy[i] = f.cos_h * dy - f.sin_h * dx;
  }
}

void from_frame(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f) {
  for (std::size_t i = 0; i < n; ++i) {
    const float px = x[i], py = y[i];
    ox[i] = f.x0 + (f.cos_h * px - f.sin_h * py);
    oy[i] = f.y0 + (f.sin_h * px + f.cos_h * py);
  }
}

void rotate(const float* x, const float* y, float* ox, float* oy, std::size_t n, float c, float s) {
  for (std::size_t i = 0; i < n; ++i) {
    const float px = x[i], py = y[i];
    ox[i] = c * px - s * py;
    oy[i] = s * px + c * py;
  }
}

void cv_extrapolate(float x0, float y0, float vx, float vy, float t0, float dt, float* ox, float* oy, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    const float t = t0 + static_cast<float>(i) * dt;
    ox[i] = x0 + t * vx;
    oy[i] = y0 + t * vy;
  }
}

void distances(const float* ax, const float* ay, const float* bx, const float* by, float* d, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    const float dx = ax[i] - bx[i], dy = ay[i] - by[i];
    d[i] = std::sqrt(dx * dx + dy * dy);
  }
}

float masked_sum(const float* v, const uint8_t* mask, std::size_t n) {
  float s = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i]) s += v[i];
  return s;
}

void add_gaussian(float* v, const uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float sigma) {
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i]) v[i] += sigma * rng::normal(key.lo, key.hi, counter0 + static_cast<uint32_t>(i));
}

void dropout(uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float p) {
  for (std::size_t i = 0; i < n; ++i)
    if (rng::uniform(key.lo, key.hi, counter0 + static_cast<uint32_t>(i)) < p) mask[i] = 0;
}

PixelRect draw_box(float* channel, int size, const BoxPx& b) {
  const PixelRect r = box_pixel_rect(b, size);
  for (int row = r.r0; row < r.r1; ++row)
    for (int col = r.c0; col < r.c1; ++col) {
      const float dx = static_cast<float>(col) - b.cx, dy = static_cast<float>(row) - b.cy;
      const float qx = std::fabs(b.ux * dx + b.uy * dy) - b.half_length, qy = std::fabs(b.ux * dy - b.uy * dx) - b.half_width;
      const float ox = std::max(qx, 0.f), oy = std::max(qy, 0.f);
      const float sd = std::sqrt(ox * ox + oy * oy) + std::min(std::max(qx, qy), 0.f);
      float& px = channel[static_cast<std::size_t>(row) * size + col];
      px = std::max(px, edge_coverage(sd));
    }
  return r;
}

void tile_segment(float* tile, int row0, int row1, float x0, float y0, float x1, float y1, float half_width) {
  const float dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
  for (int row = row0; row < row1; ++row)
    for (int col = 0; col < kTile; ++col) {
      const float ax = static_cast<float>(col) - x0, ay = static_cast<float>(row) - y0;
      const float t = len2 > 0.f ? std::clamp((ax * dx + ay * dy) / len2, 0.f, 1.f) : 0.f;
      const float ex = ax - t * dx, ey = ay - t * dy;
      float& px = tile[row * kTile + col];
      px = std::max(px, edge_coverage(std::sqrt(ex * ex + ey * ey) - half_width));
    }
}

void tile_reach(float x0, float y0, float x1, float y1, float reach2, int tx0, int tx1, int ty0, int ty1, uint32_t* masks) {
  const float dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
  for (int ty = ty0; ty <= ty1; ++ty) {
    const float ay = (static_cast<float>(ty * kTile) + 0.5f * (kTile - 1)) - y0;
    uint32_t m = 0;
    for (int tx = tx0; tx <= tx1; ++tx) {
      const float ax = (static_cast<float>(tx * kTile) + 0.5f * (kTile - 1)) - x0;
      const float u = len2 > 0.f ? std::clamp((ax * dx + ay * dy) / len2, 0.f, 1.f) : 0.f;
      const float ex = ax - u * dx, ey = ay - u * dy;
      if (ex * ex + ey * ey <= reach2) m |= 1u << tx;
    }
    masks[ty - ty0] = m;
  }
}

void tile_composite(float* rgb, std::size_t plane, std::size_t stride, const float* cov, const float* colour, int row0, int row1) {
  for (int c = 0; c < 3; ++c)
    for (int r = row0; r < row1; ++r)
      for (int x = 0; x < kTile; ++x) {
        float& p = rgb[c * plane + static_cast<std::size_t>(r) * stride + static_cast<std::size_t>(x)];
        p += (colour[c] - p) * cov[r * kTile + x];
      }
}

void quantize_u8(const float* x, uint8_t* q, std::size_t n, float inv_scale, int32_t zero) {
  for (std::size_t i = 0; i < n; ++i) {
    const int32_t v = convert_i32(x[i] * inv_scale);
    q[i] = static_cast<uint8_t>(v == INT32_MIN ? 0 : std::clamp(v + zero, 0, kMaxActivation));
  }
}

void quantize_u8_rows(const float* x, uint8_t* q, std::size_t stride, int rows, int cols, float inv_scale, int32_t zero) {
  for (int r = 0; r < rows; ++r) quantize_u8(x + r * stride, q + r * stride, static_cast<std::size_t>(cols), inv_scale, zero);
}

void zero_rows(float* p, std::size_t stride, int rows, int cols) {
  for (int r = 0; r < rows; ++r) std::fill_n(p + r * stride, cols, 0.f);
}

void fill_rows_u8(uint8_t* p, std::size_t stride, int rows, int cols, uint8_t v) {
  for (int r = 0; r < rows; ++r) std::fill_n(p + r * stride, cols, v);
}

void quantize2_u8(const float* x, uint8_t* hi, uint8_t* lo, std::size_t n, float scale, int32_t zero) {
  const float inv = 1.f / scale, inv_lo = 127.f / scale;
  for (std::size_t i = 0; i < n; ++i) {
    const int32_t v = convert_i32(x[i] * inv);
    const int32_t h = v == INT32_MIN ? 0 : std::clamp(v + zero, 0, kMaxActivation);
    const float r = std::fma(-scale, static_cast<float>(h - zero), x[i]);
    const int32_t l = convert_i32(r * inv_lo);
    hi[i] = static_cast<uint8_t>(h);
    lo[i] = static_cast<uint8_t>(l == INT32_MIN ? 0 : std::clamp(l + 64, 0, kMaxActivation));
  }
}

float sigmoid(float x) { return 1.f / (1.f + std::exp(-x)); }

void lstm_cell(const float* gates, float* c, float* h, int hidden, int count) {
  for (int s = 0; s < count; ++s) {
    const float* g = gates + static_cast<std::size_t>(s) * 4 * hidden;
    float* cs = c + static_cast<std::size_t>(s) * hidden;
    float* hs = h + static_cast<std::size_t>(s) * hidden;
    for (int j = 0; j < hidden; ++j) {
      cs[j] = sigmoid(g[hidden + j]) * cs[j] + sigmoid(g[j]) * std::tanh(g[2 * hidden + j]);
      hs[j] = sigmoid(g[3 * hidden + j]) * std::tanh(cs[j]);
    }
  }
}

void lstm_train_cell(float* act, const float* c_prev, float* c, float* tanh_c, float* h, int hidden, int count) {
  const auto H = static_cast<std::size_t>(hidden);
  for (int s = 0; s < count; ++s) {
    const std::size_t row = static_cast<std::size_t>(s) * H;
    float* a = act + 4 * row;
    for (std::size_t j = 0; j < H; ++j) {
      const float i = sigmoid(a[j]), f = sigmoid(a[H + j]), g = std::tanh(a[2 * H + j]), o = sigmoid(a[3 * H + j]);
      a[j] = i;
      a[H + j] = f;
      a[2 * H + j] = g;
      a[3 * H + j] = o;
      const float cn = f * c_prev[row + j] + i * g, tc = std::tanh(cn);
      c[row + j] = cn;
      tanh_c[row + j] = tc;
      h[row + j] = o * tc;
    }
  }
}

void lstm_train_cell_backward(const float* act, const float* tanh_c, const float* c_prev, const float* dh, std::size_t dh_stride,
                              const float* dc, float* d_act, float* dc_prev, int hidden, int count) {
  const auto H = static_cast<std::size_t>(hidden);
  for (int s = 0; s < count; ++s) {
    const std::size_t row = static_cast<std::size_t>(s) * H;
    const float* a = act + 4 * row;
    const float* dhs = dh + static_cast<std::size_t>(s) * dh_stride;
    float* d = d_act + 4 * row;
    for (std::size_t j = 0; j < H; ++j) {
      const float i = a[j], f = a[H + j], g = a[2 * H + j], o = a[3 * H + j], tc = tanh_c[row + j], dhj = dhs[j];
      const float dck = dc[row + j] + dhj * o * (1.f - tc * tc);
      d[j] = dck * g * (i * (1.f - i));
      d[H + j] = dck * c_prev[row + j] * (f * (1.f - f));
      d[2 * H + j] = dck * i * (1.f - g * g);
      d[3 * H + j] = dhj * tc * (o * (1.f - o));
      dc_prev[row + j] = dck * f;
    }
  }
}

void softmax(float* x, int n) {
  if (n <= 0) return;
  const float mx = *std::max_element(x, x + n);
  float sum = 0;
  for (int i = 0; i < n; ++i) sum += (x[i] = std::exp(x[i] - mx));
  for (int i = 0; i < n; ++i) x[i] /= sum;
}

void mcg_combine(float* set, float* gated, const float* gate, int d, int n, const uint8_t* valid, float* context) {
  for (int j = 0; j < d; ++j) {
    bool any = false;
    float pooled = 0;
    for (int i = 0; i < n; ++i) {
      float& g = gated[static_cast<std::size_t>(i) * d + j];
      float& v = set[static_cast<std::size_t>(i) * d + j];
      g *= gate[j];
      if (valid[i]) {
        pooled = any ? std::max(pooled, g) : g;
        any = true;
        v += g;
      } else {
        v = 0.f;
      }
    }
    if (any) context[j] += pooled;
  }
}

void attention_head(const float* q, std::size_t ldq, int nq, const float* k, std::size_t ldk, const float* v, std::size_t ldv, int nk,
                    int dh, float scale, float* out, std::size_t ldo) {
  float s[kMaxAttentionKeys];
  for (int i = 0; i < nq; ++i) {
    for (int j = 0; j < nk; ++j) {
      float dot = 0;
      for (int t = 0; t < dh; ++t) dot += q[i * ldq + t] * k[j * ldk + t];
      s[j] = dot * scale;
    }
    softmax(s, nk);
    for (int t = 0; t < dh; ++t) {
      float acc = 0;
      for (int j = 0; j < nk; ++j) acc += s[j] * v[j * ldv + t];
      out[i * ldo + t] = acc;
    }
  }
}

void interleave(const float* planes, std::size_t plane_stride, int channels, std::size_t pixels, float* out) {
  const auto n = static_cast<std::size_t>(channels);
  for (std::size_t c = 0; c < n; ++c)
    for (std::size_t p = 0; p < pixels; ++p) out[p * n + c] = planes[c * plane_stride + p];
}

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
        for (std::size_t n = 0; n < O; ++n)
          for (std::size_t t = 0; t < K; ++t) o[n] = std::fma(p[t], wc[t * O + n], o[n]);
      }
  }
}

void patch_conv_weight_grad(const float* patches, const PatchBlock* blocks, int rasters, int channels, int c0, int c1, int kk,
                            const float* dout, int out_channels, int grid, float* dw) {
  const auto O = static_cast<std::size_t>(out_channels), G = static_cast<std::size_t>(grid), K = static_cast<std::size_t>(kk);
  for (int c = c0; c < c1; ++c)
    for (std::size_t t = 0; t < K; ++t)
      for (std::size_t n = 0; n < O; ++n) {
        float acc = 0.f;
        for (int r = 0; r < rasters; ++r) {
          const PatchBlock& b = blocks[static_cast<std::size_t>(r) * static_cast<std::size_t>(channels) + static_cast<std::size_t>(c)];
          const float* p = patches + b.offset;
          for (int i = b.i0; i < b.i1; ++i)
            for (int j = b.j0; j < b.j1; ++j, p += K)
              acc = std::fma(p[t], dout[((static_cast<std::size_t>(r) * G + static_cast<std::size_t>(i)) * G + static_cast<std::size_t>(j)) * O + n], acc);
        }
        dw[(static_cast<std::size_t>(c) * K + t) * O + n] = acc;
      }
}

}  // namespace

const KernelTable kTable = {Isa::kScalar, to_frame,   from_frame,   rotate, cv_extrapolate,
                            distances,    masked_sum, add_gaussian, dropout, draw_box, tile_segment, tile_reach, tile_composite,
                            gemm_u8s8_scalar, quantize_u8, quantize2_u8, quantize_u8_rows, zero_rows, fill_rows_u8, lstm_cell, lstm_train_cell, lstm_train_cell_backward, softmax, mcg_combine, attention_head,
                            interleave, patch_conv, patch_conv_weight_grad};

}  // namespace trajrobust::kernels::scalar
