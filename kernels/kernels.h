// The kernel table: every vectorised kernel the engine calls, one entry per
// operation, filled per ISA and chosen once (isa.h). Orchestration code calls
// through `kernels()` and never knows which ISA runs. The scalar table is the
// reference twin every SIMD version is tested against.
#pragma once

#include <cstddef>
#include <cstdint>

#include "kernels/isa.h"

namespace trajrobust::kernels {

// World -> agent frame: p' = R(-h) (p - origin), with cos_h, sin_h of the frame's heading h.
struct Frame {
  float x0 = 0, y0 = 0, cos_h = 1, sin_h = 0;
};

// Counter-based random numbers (rng_spec.h): value i of a stream depends only on (key, i).
struct RngKey {
  uint32_t lo = 0, hi = 0;
};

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
};

const KernelTable& kernels();             // the active ISA's table
const KernelTable& kernels_for(Isa isa);  // a given ISA's (throws if this CPU cannot run it)

}  // namespace trajrobust::kernels
