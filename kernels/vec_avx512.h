// 16-wide float / uint32 vectors for AVX-512 (F, BW, DQ, VL). Included only by
// kernels_avx512.cpp, inside its target region.
#pragma once

#include <immintrin.h>

#include <cstddef>
#include <cstdint>

namespace trajrobust::kernels::avx512 {

struct VF {
  static constexpr int N = 16;
  __m512 v;
  VF() = default;
  VF(__m512 x) : v(x) {}
  static __mmask16 tail_mask(int n) { return static_cast<__mmask16>((1u << n) - 1u); }
  static VF set1(float x) { return _mm512_set1_ps(x); }
  static VF load(const float* p) { return _mm512_loadu_ps(p); }
  static VF load(const float* p, int n) { return _mm512_maskz_loadu_ps(tail_mask(n), p); }
  void store(float* p) const { _mm512_storeu_ps(p, v); }
  void store(float* p, int n) const { _mm512_mask_storeu_ps(p, tail_mask(n), v); }
  static VF load_flags(const uint8_t* p, int n) {
    const __m128i b = _mm_maskz_loadu_epi8(tail_mask(n), p);
    const __m512i w = _mm512_min_epu32(_mm512_cvtepu8_epi32(b), _mm512_set1_epi32(1));
    return _mm512_cvtepi32_ps(w);
  }
  float sum() const { return _mm512_reduce_add_ps(v); }
};
inline VF operator+(VF a, VF b) { return _mm512_add_ps(a.v, b.v); }
inline VF operator-(VF a, VF b) { return _mm512_sub_ps(a.v, b.v); }
inline VF operator*(VF a, VF b) { return _mm512_mul_ps(a.v, b.v); }
inline VF fma(VF a, VF b, VF c) { return _mm512_fmadd_ps(a.v, b.v, c.v); }
inline VF fnma(VF a, VF b, VF c) { return _mm512_fnmadd_ps(a.v, b.v, c.v); }
inline VF sqrt(VF a) { return _mm512_sqrt_ps(a.v); }
inline VF min(VF a, VF b) { return _mm512_min_ps(a.v, b.v); }
inline VF max(VF a, VF b) { return _mm512_max_ps(a.v, b.v); }
inline VF abs(VF a) { return _mm512_abs_ps(a.v); }
inline VF round_nearest(VF a) { return _mm512_roundscale_ps(a.v, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
inline VF select_lt(VF a, VF b, VF x, VF y) { return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a.v, b.v, _CMP_LT_OQ), y.v, x.v); }
inline uint32_t le_bits(VF a, VF b) { return _mm512_cmp_ps_mask(a.v, b.v, _CMP_LE_OQ); }  // bit i: a[i] <= b[i]
// `a` as computed: GCC fuses a product and a following add into an FMA in C++
// (-ffp-contract=fast); a product passed through here stays rounded on its own.
inline VF unfused(VF a) {
  __asm__("" : "+v"(a.v));
  return a;
}
inline VF operator/(VF a, VF b) { return _mm512_div_ps(a.v, b.v); }
// 1 / a: the 14-bit estimate and one Newton step (~23 bits); a division costs 5x more here.
inline VF reciprocal(VF a) {
  const __m512 r = _mm512_rcp14_ps(a.v);
  return _mm512_mul_ps(r, _mm512_fnmadd_ps(a.v, r, _mm512_set1_ps(2.f)));
}
inline float max_of(VF a) { return _mm512_reduce_max_ps(a.v); }

struct VI {
  static constexpr int N = 16;
  __m512i v;
  VI() = default;
  VI(__m512i x) : v(x) {}
  static VI set1(uint32_t x) { return _mm512_set1_epi32(static_cast<int>(x)); }
  static VI iota(uint32_t base) {
    return _mm512_add_epi32(_mm512_set1_epi32(static_cast<int>(base)),
                            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
  }
  VI shr(int k) const { return _mm512_srli_epi32(v, static_cast<unsigned>(k)); }
  VI shl(int k) const { return _mm512_slli_epi32(v, static_cast<unsigned>(k)); }
  VF to_float() const { return _mm512_cvtepi32_ps(v); }
  static VI from_bits(VF f) { return _mm512_castps_si512(f.v); }
  VF as_float() const { return _mm512_castsi512_ps(v); }
  VI sub(VI b) const { return _mm512_sub_epi32(v, b.v); }
  static VI select_eq(VI a, VI b, VI x, VI y) { return _mm512_mask_blend_epi32(_mm512_cmpeq_epi32_mask(a.v, b.v), y.v, x.v); }
  // Round to nearest even (the MXCSR default); NaN and out-of-range give INT32_MIN.
  static VI convert(VF f) { return _mm512_cvtps_epi32(f.v); }
  VI clamp_signed(int lo, int hi) const {
    return _mm512_min_epi32(_mm512_max_epi32(v, _mm512_set1_epi32(lo)), _mm512_set1_epi32(hi));
  }
  // The low byte of each of the first n lanes (values already in 0..255).
  void store_u8(uint8_t* p, int n) const { _mm_mask_storeu_epi8(p, VF::tail_mask(n), _mm512_cvtepi32_epi8(v)); }
};
inline VI operator+(VI a, VI b) { return _mm512_add_epi32(a.v, b.v); }
inline VI operator*(VI a, VI b) { return _mm512_mullo_epi32(a.v, b.v); }
inline VI operator^(VI a, VI b) { return _mm512_xor_si512(a.v, b.v); }
inline VI operator&(VI a, VI b) { return _mm512_and_si512(a.v, b.v); }
inline VI operator|(VI a, VI b) { return _mm512_or_si512(a.v, b.v); }

}  // namespace trajrobust::kernels::avx512
