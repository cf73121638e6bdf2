// The kernel table: every vectorised kernel the engine calls, one entry per
// operation, filled per ISA and chosen once (isa.h). Orchestration code calls
// through `kernels()` and never knows which ISA runs. The scalar table is the
// reference twin every SIMD version is tested against.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "kernels/isa.h"
#include "trajrobust/aligned.h"

namespace trajrobust::kernels {

// World -> agent frame: p' = R(-h) (p - origin), with cos_h, sin_h of the frame's heading h.
struct Frame {
  float x0 = 0, y0 = 0, cos_h = 1, sin_h = 0;
};

// Counter-based random numbers (rng_spec.h): value i of a stream depends only on (key, i).
struct RngKey {
  uint32_t lo = 0, hi = 0;
};

// An oriented box in pixel coordinates (col, row) for the raster's scan converter:
// centre, unit axis along its length, half length and half width, all in pixels.
struct BoxPx {
  float cx = 0, cy = 0, ux = 1, uy = 0, half_length = 0, half_width = 0;
};

// The one coverage rule every rasterised shape follows (roads and boxes alike):
// a pixel's value is clamp(0.5 - d, 0, 1), d the signed distance in pixels from
// its centre to the shape (negative inside): a one-pixel box prefilter across
// the edge, the same at every rotation.
inline float edge_coverage(float signed_distance_px) {
  const float c = 0.5f - signed_distance_px;
  return c <= 0.f ? 0.f : (c >= 1.f ? 1.f : c);
}

// floor(v) and ceil(v) as ints, for |v| < 2^31 (a non-finite v gives what
// the cast gives, INT_MIN): the same ints as static_cast<int>(std::floor(v)),
// without the baseline build's inline SSE2 floor sequence, which was the
// tiles' binning's costliest line.
inline int floor_int(float v) {
  const int i = static_cast<int>(v);
  return i - (static_cast<float>(i) > v);
}
inline int ceil_int(float v) {
  const int i = static_cast<int>(v);
  return i + (static_cast<float>(i) < v);
}

// Int8 weights prepacked once at load for gemm_u8s8: n output channels x k
// inputs, in blocks of 16 channels x 4 inputs ([n_pad/16][k_pad/4][16][4]
// bytes, zero-padded), plus each channel's weight sum (for an activation
// zero point: sum (a - z) w = sum a w - z * col_sum). With taps > 1 (an
// implicit-GEMM convolution) k = taps * k_tap, tap-major, k_tap % 4 == 0.
struct PackedS8 {
  int n = 0, k = 0, n_pad = 0, k_pad = 0;
  AlignedVector<int8_t> data;
  std::vector<int32_t> col_sum;
};
// From row-major weights w[n][k].
PackedS8 pack_s8(const int8_t* w, int n, int k);
// Where weight (channel j, input t) lives in PackedS8::data: blocks of 16
// channels x 4 inputs, a channel block's K steps contiguous.
inline std::size_t packed_index(int k_pad, int j, int t) {
  return (static_cast<std::size_t>(j / 16) * static_cast<std::size_t>(k_pad / 4) + static_cast<std::size_t>(t / 4)) * 64 +
         static_cast<std::size_t>(j % 16) * 4 + static_cast<std::size_t>(t % 4);
}
inline int8_t packed_weight(const PackedS8& w, int j, int t) { return w.data[packed_index(w.k_pad, j, t)]; }
// Activations for gemm_u8s8 are u8 in [0, kMaxActivation]: 7 bits, so the
// AVX2 / AVX-512BW path (vpmaddubsw: pairs of u8 x s8 summed into int16)
// cannot saturate and every ISA gives the same exact int32 results.
inline constexpr int kMaxActivation = 127;

// Where GEMM row i lives in a strided 2-D layout: rows come in groups of
// `group` (an image row), of which the first `valid` exist; row i is at
// (i / group) * group_stride + (i % group) * ld elements. group == 0: one
// group of every row (plain row-major with stride ld).
struct RowMap {
  int group = 0, valid = 0;
  std::size_t group_stride = 0, ld = 0;
  static RowMap dense(std::size_t ld) { return RowMap{0, 0, 0, ld}; }
};

// The activation operand: row i, tap t, input byte q is data[i * row_stride +
// tap_offset[t] + q] (taps == 1: tap_offset may be null; taps <= kMaxTaps). Every row must have
// w.k_pad / taps readable bytes per tap; with taps > 1 or tap_first, rows up to m rounded up
// to kGemmRowBlock must be readable too (gemm_readable_rows).
struct GemmA {
  const uint8_t* data = nullptr;
  std::size_t row_stride = 0;
  int m = 0;
  const int32_t* tap_offset = nullptr;
  int taps = 1;
  // Two-digit (14-bit) activations: the low digit, laid out exactly as `data`
  // (a ~ scale (hi - a_zero) + scale / 127 (lo - kLowZero)); null: one digit.
  const uint8_t* lo = nullptr;
  // Rows in groups (a convolution's output rows): row i starts at
  // (i / group) * group_stride + (i % group) * row_stride. Tiles taller than
  // three rows address rows three at a time, so with group % 3 != 0 the GEMM
  // runs three-row tiles only (gemm_tile_rows says when that costs nothing).
  // 0: no groups.
  int group = 0;
  std::size_t group_stride = 0;
  // Some of the weights' taps only (a planar convolution skipping input rows
  // that hold one code throughout): tap t reads `tap_k` inputs (a multiple of
  // 4) against the weights from input tap_first[t] of each channel's K. Null:
  // tap t takes inputs t * (k / taps) on, every tap present.
  const int32_t* tap_first = nullptr;
  int tap_k = 0;
  // Each channel's starting value of the (high-digit) sum, [w.n_pad]: what the
  // skipped taps contribute, so every c[i][j] stays the full exact sum. Null: 0.
  const int32_t* acc_init = nullptr;
};
inline constexpr int32_t kLowZero = 64;  // the low digit's zero point
inline constexpr int kMaxTaps = 128;
inline constexpr int kGemmRowBlock = 72;  // a multiple of every ISA's tile height (24, 12, 9, 6, 3)
inline int gemm_readable_rows(int m) { return (m + kGemmRowBlock - 1) / kGemmRowBlock * kGemmRowBlock; }
// The tallest row tile `isa`'s gemm_u8s8 runs for n output channels with
// `digits`-digit activations (1 for the scalar reference).
int gemm_tile_rows(Isa isa, int n, int digits);

// What gemm_u8s8 does with each exact int32 result c[i][j] (j < w.n), and
// c_lo[i][j] of the low digit when a.lo is set:
//   kS32: stores c (one digit only);
//   else  v = fma(scale[j], float(c - a_zero * col_sum[j]), bias[j]),
//         fma(scale_lo[j], float(c_lo - kLowZero * col_sum[j]), v) if a.lo,
//         v + out[i][j] if accumulate (kF32: adds to what the output holds),
//         fma(res_scale, float(residual[i][j] - res_zero), v) if residual,
//         fma(res_scale_lo, float(residual_lo[i][j] - kLowZero), v) if residual_lo,
//         max(v, 0) if relu; kF32 stores v, kU8 stores
//         hi = clamp(nearbyint(v * out_inv_scale) + out_zero, 0, kMaxActivation)
//         and, if data_lo, lo = clamp(nearbyint(fma(-out_scale, float(hi -
//         out_zero), v) * out_inv_lo) + kLowZero, 0, kMaxActivation).
// Every ISA computes these with the same roundings: identical bytes.
struct GemmOut {
  enum Kind { kS32, kF32, kU8 } kind = kS32;
  void* data = nullptr;
  RowMap map;
  const float* scale = nullptr;     // [n] (kF32, kU8)
  const float* scale_lo = nullptr;  // [n] with a two-digit input
  const float* bias = nullptr;   // [n] or null
  int32_t a_zero = 0;
  bool accumulate = false;  // kF32 only
  bool relu = false;
  const uint8_t* residual = nullptr;  // u8, rows addressed by res_map (group and valid from map)
  RowMap res_map;
  float res_scale = 0.f;
  int32_t res_zero = 0;
  const uint8_t* residual_lo = nullptr;  // its low digit, laid out as residual
  float res_scale_lo = 0.f;
  float out_inv_scale = 1.f;
  int32_t out_zero = 0;
  uint8_t* data_lo = nullptr;  // kU8: the low digit, laid out as data
  float out_scale = 1.f, out_inv_lo = 127.f;
};

// One channel's patches in a patchify convolution's sparse input: the patch
// rows [i0, i1) and columns [j0, j1) of the output grid, row-major from
// `offset` floats into the patch buffer, each patch's kk values ([ky][kx])
// side by side. Every patch outside the block is zero.
struct PatchBlock {
  int i0 = 0, i1 = 0, j0 = 0, j1 = 0;
  std::size_t offset = 0;
};
static_assert(sizeof(PatchBlock) == 3 * sizeof(int64_t), "a PatchBlock is three int64s (the tensor training keeps them in)");

// The rows and columns draw_box touches: [c0, c1) x [r0, r1), clipped to the channel.
// Empty (c0 >= c1 or r0 >= r1) for a box off the channel or with a non-finite value.
struct PixelRect {
  int c0 = 0, c1 = 0, r0 = 0, r1 = 0;
  bool empty() const { return c0 >= c1 || r0 >= r1; }
  int width() const { return c1 - c0; }
  int height() const { return r1 - r0; }
};
PixelRect box_pixel_rect(const BoxPx& box, int size);

struct KernelTable {
  Isa isa;
  // Points into / out of an agent frame; vectors (velocities) are only rotated.
  void (*to_frame)(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f);
  void (*from_frame)(const float* x, const float* y, float* ox, float* oy, std::size_t n, Frame f);
  void (*rotate)(const float* x, const float* y, float* ox, float* oy, std::size_t n, float cos_a, float sin_a);
  // Constant velocity: ox[i] = x0 + (t0 + i*dt) * vx, likewise y.
  void (*cv_extrapolate)(float x0, float y0, float vx, float vy, float t0, float dt, float* ox, float* oy, std::size_t n);
  // d[i] = |a_i - b_i|
  void (*distances)(const float* ax, const float* ay, const float* bx, const float* by, float* d, std::size_t n);
  // sum of v[i] where mask[i] != 0
  float (*masked_sum)(const float* v, const uint8_t* mask, std::size_t n);
  // v[i] += sigma * N(0,1)[key, counter0 + i] where mask[i] != 0
  void (*add_gaussian)(float* v, const uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float sigma);
  // mask[i] = 0 where U(0,1)[key, counter0 + i] < p
  void (*dropout)(uint8_t* mask, std::size_t n, RngKey key, uint32_t counter0, float p);
  // Scan-converts `box` into a size x size row-major channel: every pixel within
  // one pixel of the box becomes max(old, edge_coverage(signed distance)).
  // Returns the pixels it visited, box_pixel_rect(box, size).
  PixelRect (*draw_box)(float* channel, int size, const BoxPx& box);
  // Max-combines into a kTile x kTile row-major tile the coverage of the line
  // (x0, y0)-(x1, y1) (tile pixel coordinates: pixel centres at integers) of
  // half width `half_width` px: edge_coverage(distance - half_width), rows
  // [row0, row1) only.
  void (*tile_segment)(float* tile, int row0, int row1, float x0, float y0, float x1, float y1, float half_width);
  // The tiles a road segment is binned into: for each tile row ty in [ty0,
  // ty1], masks[ty - ty0] gets bit tx (tx0 <= tx <= tx1 < 32) where the tile's
  // centre (tx * kTile + (kTile - 1) / 2, likewise ty; raster pixels) is
  // within squared distance reach2 of the segment (x0, y0)-(x1, y1). Plain
  // products and sums in the order of the road's segment distance (no fused
  // multiply-add, an exact division, std::clamp's comparisons), so every ISA
  // bins alike.
  void (*tile_reach)(float x0, float y0, float x1, float y1, float reach2, int tx0, int tx1, int ty0, int ty1, uint32_t* masks);
  // Composites a feature over tile rows [row0, row1) of a tile inside three
  // planes, plane c at rgb + c * plane, rows `stride` floats apart:
  // p[r][x] += (colour[c] - p[r][x]) * cov[r * kTile + x], x < kTile, c < 3.
  void (*tile_composite)(float* rgb, std::size_t plane, std::size_t stride, const float* cov, const float* colour, int row0, int row1);
  // c[i][j] = sum_t a[i][t] * w[j][t], i < a.m, j < w.n: u8 activations
  // (values <= kMaxActivation) times prepacked s8 weights, exact int32, then
  // the fused epilogue `out`. AVX-512 VNNI: vpdpbusd; AVX2 / AVX-512BW:
  // vpmaddubsw + vpmaddwd; register-blocked tiles of up to kGemmRowBlock rows
  // x 64 channels; scalar: the reference.
  void (*gemm_u8s8)(const GemmA& a, const PackedS8& w, const GemmOut& out);
  // q[i] = clamp(nearbyint(x[i] * inv_scale) + zero, 0, kMaxActivation); NaN -> 0.
  // Exact: every ISA gives the same bytes.
  void (*quantize_u8)(const float* x, uint8_t* q, std::size_t n, float inv_scale, int32_t zero);
  // Two u7 digits for 14-bit activations: hi as quantize_u8, then the
  // remainder r = fma(-scale, hi - zero, x) as lo = clamp(nearbyint(r * 127 /
  // scale) + 64, 0, 127): x ~ scale (hi - zero) + scale / 127 (lo - 64). Exact.
  void (*quantize2_u8)(const float* x, uint8_t* hi, uint8_t* lo, std::size_t n, float scale, int32_t zero);
  // Blocks of `rows` rows of `cols` elements, rows `stride` elements apart
  // (a rectangle of a raster plane), in one call: a raster's ink is a few
  // hundred rectangles of about 9 x 9 pixels, and a call per row cost more
  // than the work. quantize_u8 of each row; each element set to 0; to v.
  void (*quantize_u8_rows)(const float* x, uint8_t* q, std::size_t stride, int rows, int cols, float inv_scale, int32_t zero);
  void (*zero_rows)(float* p, std::size_t stride, int rows, int cols);
  void (*fill_rows_u8)(uint8_t* p, std::size_t stride, int rows, int cols, uint8_t v);
  // One LSTM step's cell for `count` samples: gates [count][4 * hidden]
  // pre-activations in PyTorch's order (i, f, g, o); c [count][hidden] is
  // updated to sigmoid(f) c + sigmoid(i) tanh(g) and h [count][hidden] set to
  // sigmoid(o) tanh(c). SIMD: polynomial exp (kernels_generic.inc) to a few ulp.
  void (*lstm_cell)(const float* gates, float* c, float* h, int hidden, int count);
  // Training's cell (the LSTM encoder's and decoder's hand-written forward and backward,
  // src/train/torch_models.cpp), keeping what the backward reads: act
  // [count][4 * hidden] holds the pre-activations (i, f, g, o) and becomes
  // their activations (sigmoid, sigmoid, tanh, sigmoid); c = f c_prev + i g,
  // tanh_c = tanh(c), h = o tanh_c, each [count][hidden] (c may be c_prev).
  // SIMD: the polynomial exp, to a few ulp of the scalar twin's libm.
  void (*lstm_train_cell)(float* act, const float* c_prev, float* c, float* tanh_c, float* h, int hidden, int count);
  // Its backward from that step's act, tanh_c and c_prev and the gradients of
  // h (dh, rows dh_stride floats apart) and c (dc): with dc_k = dc + dh o (1 -
  // tanh_c^2), d_act [count][4 * hidden] = (dc_k g i (1 - i), dc_k c_prev f (1
  // - f), dc_k i (1 - g^2), dh tanh_c o (1 - o)) and dc_prev = dc_k f (may be
  // dc). Products and sums only; a few ulp across ISAs (fused where a compiler fuses).
  void (*lstm_train_cell_backward)(const float* act, const float* tanh_c, const float* c_prev, const float* dh,
                                   std::size_t dh_stride, const float* dc, float* d_act, float* dc_prev, int hidden, int count);
  // x[0 .. n) <- softmax(x), max-subtracted.
  void (*softmax)(float* x, int n);
  // Multi-context gating's combine over a set of n elements of d floats
  // (element i at [i * d]): gated_i *= gate; valid elements get set_i +=
  // gated_i, the others set_i = 0; context += max over valid gated_i (nothing
  // if none is valid). Exact (no fused operations): every ISA agrees.
  void (*mcg_combine)(float* set, float* gated, const float* gate, int d, int n, const uint8_t* valid, float* context);
  // One attention head: out_i = sum_j softmax_j(scale * q_i . k_j) v_j for
  // nq queries and nk <= kMaxAttentionKeys keys of dh floats (rows at the given strides).
  void (*attention_head)(const float* q, std::size_t ldq, int nq, const float* k, std::size_t ldk, const float* v,
                         std::size_t ldv, int nk, int dh, float scale, float* out, std::size_t ldo);
  // Planar channels to interleaved (channels-last): out[p * channels + c] =
  // planes[c * plane_stride + p] for p < pixels, c < channels. SIMD: 8 x 8
  // transposes in registers; into a 32-byte aligned `out` of 64 pixels or
  // more, non-temporal stores (the output is not left in the caches). Exact (a copy).
  void (*interleave)(const float* planes, std::size_t plane_stride, int channels, std::size_t pixels, float* out);
  // A patchify convolution (stride = kernel k, kk = k * k) of one sparse
  // raster, MotionCNN training's stem: out [grid][grid][out_channels] =
  // sum over channels c and each patch's values t of patch[t] * w[(c * kk + t)
  // * out_channels + o], where channel c's patches are blocks[c]'s (every
  // other patch is zero). Each output a chain of fused multiply-adds from
  // zero, channels then t in order: exact, every ISA gives the same bytes.
  void (*patch_conv)(const float* patches, const PatchBlock* blocks, int channels, int kk, const float* w, int out_channels,
                     int grid, float* out);
  // Its weight's gradient for channels [c0, c1) over `rasters` rasters
  // (raster r's blocks at blocks[r * channels], its output gradient dout
  // [r][grid][grid][out_channels]): dw[(c * kk + t) * out_channels + o] = sum
  // over rasters, then their patches (i, j) in block order, of patch[t] *
  // dout[r][i][j][o]. A chain of fused multiply-adds from zero: exact.
  void (*patch_conv_weight_grad)(const float* patches, const PatchBlock* blocks, int rasters, int channels, int c0, int c1,
                                 int kk, const float* dout, int out_channels, int grid, float* dw);
};
inline constexpr int kMaxAttentionKeys = 256;

// x86's float -> int32 conversion: round to nearest even, NaN or out of range
// -> INT32_MIN (cvtps2dq); the scalar twins use it so every ISA agrees.
inline int32_t convert_i32(float v) {
  const float r = std::nearbyint(v);
  return (r >= -2147483648.f && r < 2147483648.f) ? static_cast<int32_t>(r) : INT32_MIN;
}

inline constexpr int kTile = 16;  // tile_segment's tile side

// Runs `rounds` rounds of independent vpdpbusd chains and returns the MACs
// done (the machine's int8 peak probe; AVX-512 VNNI only: check isa_supported).
uint64_t int8_peak_probe(uint64_t rounds, int32_t* sink);
// The same on AVX2 (vpmaddubsw + vpmaddwd + vpaddd, the AVX2 GEMM's sequence; check isa_supported(kAvx2)).
uint64_t int8_peak_probe_avx2(uint64_t rounds, int32_t* sink);
// The probe of the best int8 sequence this CPU runs: vpdpbusd on AVX-512
// VNNI, else the AVX2 kernel's; `run` is null where it has neither.
struct Int8Probe {
  const char* name;
  uint64_t (*run)(uint64_t rounds, int32_t* sink);
};
Int8Probe best_int8_probe();

const KernelTable& kernels();             // the active ISA's table
const KernelTable& kernels_for(Isa isa);  // a given ISA's (throws if this CPU cannot run it)

}  // namespace trajrobust::kernels
