// Int8 convolutions on gemm_u8s8: NHWC u8 images with a zero-point border, and
// convolutions as implicit GEMMs (no im2col): each kernel tap is an offset
// into the padded input. Stride 1 runs over the whole padded grid at once
// (the row map drops the border columns); other strides as one GEMM too,
// whose rows come in groups of one output row (GemmA::group). A planar (CHW) input, as the raster is, runs as taps over (channel,
// kernel row) with the kernel's columns contiguous.
#pragma once

#include <cstdint>
#include <vector>

#include "kernels/kernels.h"

namespace trajrobust::kernels {

// An NHWC u8 image with a border of `pad` pixels held at `border` (the zero
// point), and slack past the end so row tiles may overrun (GemmA's contract).
// A two-digit image has a second plane `lo` laid out the same (border kLowZero).
struct ImageU8 {
  int h = 0, w = 0, c = 0, pad = 0;
  AlignedVector<uint8_t> data, lo;
  // Allocates the buffer(s) and sets every byte to the border values.
  void reset(int height, int width, int channels, int padding, uint8_t border, int digits = 1);
  int digits() const { return lo.empty() ? 1 : 2; }
  int padded_w() const { return w + 2 * pad; }
  std::size_t row_stride() const { return static_cast<std::size_t>(padded_w()) * c; }
  // Pixel (y, x) of the image proper; -pad <= y, x.
  uint8_t* at(int y, int x) { return data.data() + (static_cast<std::size_t>(y + pad) * padded_w() + (x + pad)) * c; }
  const uint8_t* at(int y, int x) const { return data.data() + (static_cast<std::size_t>(y + pad) * padded_w() + (x + pad)) * c; }
};

// A convolution's int8 weights and its per-channel epilogue constants.
struct ConvS8 {
  int in = 0, out = 0, k = 1, stride = 1, pad = 0;
  bool planar = false;  // weights [out][in][ky][kx] for a planar input; else [out][ky][kx][in] (in % 4 == 0)
  PackedS8 w;
  std::vector<float> scale, bias;  // per output channel: input scale x weight scale (x batch-norm), folded bias
  std::vector<float> scale_lo;     // scale / 127: a two-digit input's low digit
  int32_t in_zero = 0;             // the input's zero point
  // Planar only, for skipping rows (conv_planar_u8s8's `live`): per output
  // channel, each tap's (channel, kernel row's) weight sum, [in * k][w.n_pad],
  // and each input channel's (its k taps'), [in][w.n_pad].
  struct SkipSums {
    std::vector<int32_t> tap, channel;
  } skip_sums;
};
// Fills conv.skip_sums from its packed weights (once, at load).
void set_skip_sums(ConvS8& conv);

// What the convolution writes: relu, an optional u8 residual image the same
// size as the output, and the output's range (scale, zero; its digits are
// the output image's). Inputs and residuals of two digits are read as such.
struct ConvEpilogue {
  bool relu = false;
  const ImageU8* residual = nullptr;
  float res_scale = 0.f;
  int32_t res_zero = 0;
  float out_scale = 1.f;
  int32_t out_zero = 0;
};

// in (NHWC, in.pad >= conv.pad) -> out (already reset to the output's size).
void conv_u8s8(const ConvS8& conv, const ImageU8& in, const ConvEpilogue& e, ImageU8& out);
// A planar input: `planes` [in][h][w] u8 with slack (planar_bytes); conv.k % 4 == 0, no padding.
// With `live` ([in] rectangles; conv.skip_sums set), channel c holds `fill` everywhere outside
// live[c]: the taps reading such rows are skipped and their exact sums
// (fill x their weights) start the accumulators instead, so the output is
// the same bytes as without `live`, for less work where the input is sparse
// (MotionCNN's raster: a target's boxes, or no road).
std::size_t planar_bytes(int channels, int h, int w);
void conv_planar_u8s8(const ConvS8& conv, const uint8_t* planes, int h, int w, const ConvEpilogue& e, ImageU8& out,
                      const PixelRect* live = nullptr, uint8_t fill = 0);

}  // namespace trajrobust::kernels
