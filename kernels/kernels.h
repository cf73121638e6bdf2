// The kernel table: every vectorised kernel the engine calls, one entry per
// operation, filled per ISA and chosen once (isa.h). Orchestration code calls
// through `kernels()` and never knows which ISA runs. The scalar table is the
// reference twin every SIMD version is tested against.
#pragma once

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

// Int8 weights prepacked once at load for gemm_u8s8: n output channels x k
// inputs, in blocks of 16 channels x 4 inputs ([n_pad/16][k_pad/4][16][4]
// bytes, zero-padded), plus each channel's weight sum (for an activation
// zero point: sum (a - z) w = sum a w - z * col_sum).
struct PackedS8 {
  int n = 0, k = 0, n_pad = 0, k_pad = 0;
  AlignedVector<int8_t> data;
  std::vector<int32_t> col_sum;
};
// From row-major weights w[n][k].
PackedS8 pack_s8(const int8_t* w, int n, int k);
// Activations for gemm_u8s8 are u8 in [0, kMaxActivation]: 7 bits, so the
// AVX2 / AVX-512BW path (vpmaddubsw: pairs of u8 x s8 summed into int16)
// cannot saturate and every ISA gives the same exact int32 results.
inline constexpr int kMaxActivation = 127;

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
  void (*draw_box)(float* channel, int size, const BoxPx& box);
  // Max-combines into a kTile x kTile row-major tile the coverage of the line
  // (x0, y0)-(x1, y1) (tile pixel coordinates: pixel centres at integers) of
  // half width `half_width` px: edge_coverage(distance - half_width), rows
  // [row0, row1) only.
  void (*tile_segment)(float* tile, int row0, int row1, float x0, float y0, float x1, float y1, float half_width);
  // Composites a feature over tile rows [row0, row1): rgb[c][i] += (colour[c] - rgb[c][i]) * cov[i], c < 3.
  void (*tile_composite)(float* rgb, const float* cov, const float* colour, int row0, int row1);
  // c[i][j] = sum_t a[i][t] * w[j][t], i < m, j < w.n: u8 activations (row
  // stride lda, values <= kMaxActivation) times prepacked s8 weights, exact
  // int32 (row stride ldc). AVX-512 VNNI: vpdpbusd; AVX2 / AVX-512BW:
  // vpmaddubsw + vpmaddwd; scalar: the reference.
  void (*gemm_u8s8)(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc);
};

inline constexpr int kTile = 16;  // tile_segment's tile side

// The rows and columns draw_box touches: [c0, c1) x [r0, r1), clipped to the channel.
// Empty (c0 >= c1 or r0 >= r1) for a box off the channel or with a non-finite value.
struct PixelRect {
  int c0 = 0, c1 = 0, r0 = 0, r1 = 0;
};
PixelRect box_pixel_rect(const BoxPx& box, int size);

// Runs `rounds` rounds of independent vpdpbusd chains and returns the MACs
// done (the machine's int8 peak probe; AVX-512 VNNI only: check isa_supported).
uint64_t int8_peak_probe(uint64_t rounds, int32_t* sink);

const KernelTable& kernels();             // the active ISA's table
const KernelTable& kernels_for(Isa isa);  // a given ISA's (throws if this CPU cannot run it)

}  // namespace trajrobust::kernels
