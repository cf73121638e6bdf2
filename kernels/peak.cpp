// The int8 peak probe: independent register-resident vpdpbusd chains, so
// neither latency nor memory binds; what bench/bench_int8.cpp divides by.
#include <immintrin.h>

#include "kernels/kernels.h"

namespace trajrobust::kernels {

__attribute__((target("avx512f,avx512bw,avx512vnni"))) uint64_t int8_peak_probe(uint64_t rounds, int32_t* sink) {
  constexpr int kChains = 12;
  __m512i acc[kChains];
  for (auto& x : acc) x = _mm512_setzero_si512();
  const __m512i a = _mm512_set1_epi32(0x01010101), b = _mm512_set1_epi32(0x01020304);
  for (uint64_t i = 0; i < rounds; ++i)
    for (auto& x : acc) {
      x = _mm512_dpbusd_epi32(x, a, b);
      __asm__ volatile("" : "+v"(x));  // keep every chain
    }
  int32_t s = 0;
  for (auto& x : acc) s += _mm512_reduce_add_epi32(x);
  *sink = s;
  return rounds * kChains * 64;  // MACs: 16 lanes x 4 products per vpdpbusd
}

}  // namespace trajrobust::kernels
