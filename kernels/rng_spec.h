// The counter-based generator behind every random perturbation, written once
// as scalar code: the scalar kernels use it directly, the SIMD kernels
// implement the same integer steps lane by lane, and the tests compare them.
// A stream is keyed by (seed, scene, agent, perturbation) (perturb/), and value
// i is a pure function of (key, i), so results do not depend on threads or
// batch order.
#pragma once

#include <cmath>
#include <cstdint>

namespace trajrobust::kernels::rng {

inline constexpr uint32_t kGolden = 0x9E3779B1u;
inline constexpr uint32_t kMix1 = 0x85EBCA6Bu, kMix2 = 0xC2B2AE35u;  // murmur3 finaliser
inline constexpr uint32_t kMix3 = 0x7FEB352Du, kMix4 = 0x846CA68Bu;  // second round, keyed by hi
inline constexpr float kUnit = 1.0f / 16777216.0f;                    // 2^-24
inline constexpr float kTwoPi = 6.28318530717958647692f;

inline uint32_t hash(uint32_t key_lo, uint32_t key_hi, uint32_t counter) {
  uint32_t h = counter * kGolden + key_lo;
  h ^= h >> 16;
  h *= kMix1;
  h ^= h >> 13;
  h *= kMix2;
  h ^= h >> 16;
  h ^= key_hi;
  h *= kMix3;
  h ^= h >> 15;
  h *= kMix4;
  h ^= h >> 16;
  return h;
}

// Uniform in (0, 1), never 0 or 1: 24 random bits, centred in their cell.
inline float uniform(uint32_t key_lo, uint32_t key_hi, uint32_t counter) {
  return (static_cast<float>(hash(key_lo, key_hi, counter) >> 8) + 0.5f) * kUnit;
}

// Standard normal number i: Box-Muller on uniforms 2i and 2i+1.
inline float normal(uint32_t key_lo, uint32_t key_hi, uint32_t i) {
  const float u1 = uniform(key_lo, key_hi, 2 * i), u2 = uniform(key_lo, key_hi, 2 * i + 1);
  return std::sqrt(-2.0f * std::log(u1)) * std::cos(kTwoPi * u2);
}

// 64-bit mixing for building keys from (seed, scene, agent, perturbation).
inline uint64_t mix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

}  // namespace trajrobust::kernels::rng
