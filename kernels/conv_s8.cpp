// Int8 convolutions as implicit GEMMs (conv_s8.h).
#include "kernels/conv_s8.h"

#include <algorithm>
#include <cstring>

#include "trajrobust/error.h"

namespace trajrobust::kernels {

namespace {

// Slack past an image: enough for a row tile of kGemmRowBlock rows at stride 2
// plus the taps' reach below the last row.
std::size_t slack_bytes(int padded_w, int c) { return (2 * static_cast<std::size_t>(kGemmRowBlock) + 12 * static_cast<std::size_t>(padded_w) + 8) * c; }

// The same position in an image's low-digit plane.
const uint8_t* lo_of(const ImageU8& im, const uint8_t* p) { return im.lo.data() + (p - im.data.data()); }

GemmOut epilogue(const ConvS8& conv, const ConvEpilogue& e, ImageU8& out, int y0) {
  GemmOut o;
  o.kind = GemmOut::kU8;
  o.scale = conv.scale.data();
  o.scale_lo = conv.scale_lo.data();
  o.bias = conv.bias.data();
  o.a_zero = conv.in_zero;
  o.relu = e.relu;
  o.out_scale = e.out_scale;
  o.out_inv_scale = 1.f / e.out_scale;
  o.out_inv_lo = static_cast<float>(kMaxActivation) / e.out_scale;
  o.out_zero = e.out_zero;
  o.data = out.at(y0, 0);
  if (out.digits() == 2) o.data_lo = const_cast<uint8_t*>(lo_of(out, out.at(y0, 0)));
  if (e.residual) {
    o.residual = e.residual->at(y0, 0);
    o.res_scale = e.res_scale;
    o.res_zero = e.res_zero;
    if (e.residual->digits() == 2) {
      o.residual_lo = lo_of(*e.residual, o.residual);
      o.res_scale_lo = e.res_scale / static_cast<float>(kMaxActivation);
    }
  }
  return o;
}

GemmA operand(const ImageU8& in, const uint8_t* base, std::size_t row_stride, int m, const int32_t* taps, int ntaps) {
  GemmA a{base, row_stride, m, taps, ntaps};
  if (in.digits() == 2) a.lo = lo_of(in, base);
  return a;
}

}  // namespace

void ImageU8::reset(int height, int width, int channels, int padding, uint8_t border, int digits) {
  h = height;
  w = width;
  c = channels;
  pad = padding;
  const std::size_t n = static_cast<std::size_t>(h + 2 * pad) * row_stride() + slack_bytes(padded_w(), c);
  data.assign(n, border);
  if (digits == 2) lo.assign(n, static_cast<uint8_t>(kLowZero));
  else lo.clear();
}

void conv_u8s8(const ConvS8& conv, const ImageU8& in, const ConvEpilogue& e, ImageU8& out) {
  if (conv.planar || in.c != conv.in || out.c != conv.out || in.pad < conv.pad || conv.in % 4 != 0 || conv.k * conv.k > kMaxTaps)
    throw Error("internal: convolution shapes do not fit");
  if (e.residual && (e.residual->h != out.h || e.residual->w != out.w || e.residual->c != out.c))
    throw Error("internal: residual shape differs from the output");
  const auto& kt = kernels();
  const int wp = in.padded_w(), shift = in.pad - conv.pad;
  int32_t taps[kMaxTaps];
  for (int ky = 0; ky < conv.k; ++ky)
    for (int kx = 0; kx < conv.k; ++kx) taps[ky * conv.k + kx] = (ky * wp + kx) * in.c;
  const int ntaps = conv.k * conv.k;
  // Where the GEMM's tiles are three rows (two digits at 48 channels and more
  // on AVX-512, every layer on AVX2), rows may come in groups of any size:
  // then only the output pixels are computed, none of the padded grid's
  // extra columns (1.29x the work at 7 x 7, 1.14x at 14 x 14).
  const bool any_group = gemm_tile_rows(kt.isa, conv.out, in.digits()) <= 3;
  if (conv.stride == 1 && !any_group) {
    // Every output row at once on the input's padded grid: row i is pixel
    // (i / wp, i % wp); the last wp - out.w columns of each grid row are dropped.
    const GemmA a = operand(in, in.data.data() + (static_cast<std::size_t>(shift) * wp + shift) * in.c, static_cast<std::size_t>(in.c),
                            out.h * wp, taps, ntaps);
    GemmOut o = epilogue(conv, e, out, 0);
    o.map = RowMap{wp, out.w, out.row_stride(), static_cast<std::size_t>(out.c)};
    if (e.residual) o.res_map = RowMap{wp, out.w, e.residual->row_stride(), static_cast<std::size_t>(e.residual->c)};
    kt.gemm_u8s8(a, conv.w, o);
    return;
  }
  // Other strides (and stride 1 with any grouping): every output pixel at
  // once too, rows in groups of one output row (for taller tiles its width
  // rounded up to a multiple of 3, the extra columns computed and dropped)
  // whose pixels are `stride` input pixels apart, and `stride` input rows
  // between groups: no im2col.
  const int group = any_group ? out.w : (out.w + 2) / 3 * 3;
  GemmA a = operand(in, in.data.data() + (static_cast<std::size_t>(shift) * wp + shift) * in.c, static_cast<std::size_t>(conv.stride) * in.c,
                    out.h * group, ntaps > 1 ? taps : nullptr, ntaps);
  a.group = group;
  a.group_stride = static_cast<std::size_t>(conv.stride) * in.row_stride();
  GemmOut o = epilogue(conv, e, out, 0);
  o.map = RowMap{group, out.w, out.row_stride(), static_cast<std::size_t>(out.c)};
  if (e.residual) o.res_map = RowMap{group, out.w, e.residual->row_stride(), static_cast<std::size_t>(e.residual->c)};
  kt.gemm_u8s8(a, conv.w, o);
}

void set_skip_sums(ConvS8& conv) {
  const int ntaps = conv.in * conv.k, n_pad = conv.w.n_pad;
  auto& tap = conv.skip_sums.tap;
  auto& channel = conv.skip_sums.channel;
  tap.assign(static_cast<std::size_t>(ntaps) * n_pad, 0);
  channel.assign(static_cast<std::size_t>(conv.in) * n_pad, 0);
  for (int t = 0; t < ntaps; ++t)
    for (int j = 0; j < conv.w.n; ++j)
      for (int q = 0; q < conv.k; ++q) {
        const int8_t v = packed_weight(conv.w, j, t * conv.k + q);
        tap[static_cast<std::size_t>(t) * n_pad + j] += v;
        channel[static_cast<std::size_t>(t / conv.k) * n_pad + j] += v;
      }
}

std::size_t planar_bytes(int channels, int h, int w) {
  return static_cast<std::size_t>(channels) * h * w + 4 * static_cast<std::size_t>(kGemmRowBlock) * 4 + static_cast<std::size_t>(w) * 4;
}

void conv_planar_u8s8(const ConvS8& conv, const uint8_t* planes, int h, int w, const ConvEpilogue& e, ImageU8& out,
                      const PixelRect* live, uint8_t fill) {
  if (!conv.planar || conv.k % 4 != 0 || conv.pad != 0 || conv.in * conv.k > kMaxTaps || out.c != conv.out)
    throw Error("internal: planar convolution shapes do not fit");
  const auto& kt = kernels();
  const int ntaps = conv.in * conv.k;
  int32_t taps[kMaxTaps];
  for (int c = 0; c < conv.in; ++c)
    for (int ky = 0; ky < conv.k; ++ky) taps[c * conv.k + ky] = (c * h + ky) * w;
  // With `live`: the accumulators start from what the skipped taps add
  // (fill x their weights).
  const int n_pad = conv.w.n_pad;
  constexpr int kMaxInit = 256;
  const ConvS8::SkipSums& sums = conv.skip_sums;
  if (live && (n_pad > kMaxInit || sums.tap.size() != static_cast<std::size_t>(ntaps) * n_pad ||
               sums.channel.size() != static_cast<std::size_t>(conv.in) * n_pad))
    throw Error("internal: planar convolution cannot skip rows (skip sums not set, or too many output channels)");
  for (int oy = 0; oy < out.h; ++oy) {
    GemmA a{planes + static_cast<std::size_t>(oy) * conv.stride * w, static_cast<std::size_t>(conv.stride), out.w, taps, ntaps};
    int32_t kept_off[kMaxTaps], kept_first[kMaxTaps];
    alignas(64) int32_t init[kMaxInit];
    if (live) {
      // The sums to add: rows [n_pad] of skip_sums.tap (a tap) or .channel (a whole channel).
      int kept = 0, skipped = 0;
      const int32_t* skipped_sum[kMaxTaps];
      const int row0 = oy * conv.stride;  // the input row of kernel row 0
      for (int c = 0; c < conv.in; ++c) {
        const PixelRect& r = live[c];
        if (r.empty() || r.r1 <= row0 || r.r0 >= row0 + conv.k) {
          skipped_sum[skipped++] = sums.channel.data() + static_cast<std::size_t>(c) * n_pad;
          continue;
        }
        for (int ky = 0; ky < conv.k; ++ky) {
          const int t = c * conv.k + ky;
          if (row0 + ky >= r.r0 && row0 + ky < r.r1) {
            kept_off[kept] = taps[t];
            kept_first[kept] = t * conv.k;
            ++kept;
          } else {
            skipped_sum[skipped++] = sums.tap.data() + static_cast<std::size_t>(t) * n_pad;
          }
        }
      }
      // 16 channels at a time in a local block (a fixed-length loop the compiler vectorises).
      for (int j0 = 0; j0 < n_pad; j0 += 16) {
        int32_t block[16] = {};
        for (int q = 0; q < skipped; ++q)
          for (int l = 0; l < 16; ++l) block[l] += skipped_sum[q][j0 + l];
        for (int l = 0; l < 16; ++l) init[j0 + l] = block[l] * static_cast<int32_t>(fill);
      }
      a.tap_offset = kept_off;
      a.taps = kept;
      a.tap_first = kept_first;
      a.tap_k = conv.k;
      a.acc_init = init;
    }
    GemmOut o = epilogue(conv, e, out, oy);
    o.map = RowMap::dense(static_cast<std::size_t>(out.c));
    kt.gemm_u8s8(a, conv.w, o);
  }
}

}  // namespace trajrobust::kernels
