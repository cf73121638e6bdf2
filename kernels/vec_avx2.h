// 8-wide float / uint32 vectors for AVX2 + FMA. Included only by
// kernels_avx2.cpp, inside its target region.
#pragma once

#include <immintrin.h>

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace trajrobust::kernels::avx2 {

struct VI;

struct VF {
  static constexpr int N = 8;
  __m256 v;
  VF() = default;
  VF(__m256 x) : v(x) {}
  static VF set1(float x) { return _mm256_set1_ps(x); }
  static VF load(const float* p) { return _mm256_loadu_ps(p); }
  static VF load(const float* p, int n) { return _mm256_maskload_ps(p, tail_mask(n)); }
  void store(float* p) const { _mm256_storeu_ps(p, v); }
  void store(float* p, int n) const { _mm256_maskstore_ps(p, tail_mask(n), v); }
  // n bytes of 0/1 flags as 0.0 / 1.0
  static VF load_flags(const uint8_t* p, int n) {
    alignas(8) uint8_t tmp[8] = {};
    for (int i = 0; i < n; ++i) tmp[i] = p[i];
    const __m128i b = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(tmp));
    const __m256i w = _mm256_cvtepu8_epi32(b);
    return _mm256_cvtepi32_ps(_mm256_min_epi32(w, _mm256_set1_epi32(1)));
  }
  static __m256i tail_mask(int n) {
    const __m256i idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), idx);
  }
  // lanes where a < b take x, others y
  float sum() const {
    __m128 lo = _mm256_castps256_ps128(v), hi = _mm256_extractf128_ps(v, 1);
    lo = _mm_add_ps(lo, hi);
    lo = _mm_add_ps(lo, _mm_movehl_ps(lo, lo));
    lo = _mm_add_ss(lo, _mm_shuffle_ps(lo, lo, 1));
    return _mm_cvtss_f32(lo);
  }
};
inline VF operator+(VF a, VF b) { return _mm256_add_ps(a.v, b.v); }
inline VF operator-(VF a, VF b) { return _mm256_sub_ps(a.v, b.v); }
inline VF operator*(VF a, VF b) { return _mm256_mul_ps(a.v, b.v); }
inline VF fma(VF a, VF b, VF c) { return _mm256_fmadd_ps(a.v, b.v, c.v); }   // a*b + c
inline VF fnma(VF a, VF b, VF c) { return _mm256_fnmadd_ps(a.v, b.v, c.v); } // c - a*b
inline VF sqrt(VF a) { return _mm256_sqrt_ps(a.v); }
inline VF min(VF a, VF b) { return _mm256_min_ps(a.v, b.v); }
inline VF max(VF a, VF b) { return _mm256_max_ps(a.v, b.v); }
inline VF abs(VF a) { return _mm256_andnot_ps(_mm256_set1_ps(-0.0f), a.v); }
inline VF round_nearest(VF a) { return _mm256_round_ps(a.v, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
inline VF select_lt(VF a, VF b, VF x, VF y) { return _mm256_blendv_ps(y.v, x.v, _mm256_cmp_ps(a.v, b.v, _CMP_LT_OQ)); }
inline uint32_t le_bits(VF a, VF b) { return static_cast<uint32_t>(_mm256_movemask_ps(_mm256_cmp_ps(a.v, b.v, _CMP_LE_OQ))); }  // bit i: a[i] <= b[i]
// `a` as computed: GCC fuses a product and a following add into an FMA in C++
// (-ffp-contract=fast); a product passed through here stays rounded on its own.
inline VF unfused(VF a) {
  __asm__("" : "+x"(a.v));
  return a;
}
inline VF operator/(VF a, VF b) { return _mm256_div_ps(a.v, b.v); }
// 1 / a: the 12-bit estimate and one Newton step (~22 bits); a division costs 5x more here.
inline VF reciprocal(VF a) {
  const __m256 r = _mm256_rcp_ps(a.v);
  return _mm256_mul_ps(r, _mm256_fnmadd_ps(a.v, r, _mm256_set1_ps(2.f)));
}
inline float max_of(VF a) {
  __m128 m = _mm_max_ps(_mm256_castps256_ps128(a.v), _mm256_extractf128_ps(a.v, 1));
  m = _mm_max_ps(m, _mm_movehl_ps(m, m));
  m = _mm_max_ss(m, _mm_shuffle_ps(m, m, 1));
  return _mm_cvtss_f32(m);
}

struct VI {
  static constexpr int N = 8;
  __m256i v;
  VI() = default;
  VI(__m256i x) : v(x) {}
  static VI set1(uint32_t x) { return _mm256_set1_epi32(static_cast<int>(x)); }
  static VI iota(uint32_t base) { return _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(base)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)); }
  VI shr(int k) const { return _mm256_srli_epi32(v, k); }
  VI shl(int k) const { return _mm256_slli_epi32(v, k); }
  VF to_float() const { return _mm256_cvtepi32_ps(v); }  // exact for values < 2^24
  static VI from_bits(VF f) { return _mm256_castps_si256(f.v); }
  VF as_float() const { return _mm256_castsi256_ps(v); }
  VI sub(VI b) const { return _mm256_sub_epi32(v, b.v); }
  static VI select_eq(VI a, VI b, VI x, VI y) { return _mm256_blendv_epi8(y.v, x.v, _mm256_cmpeq_epi32(a.v, b.v)); }
  // Round to nearest even (the MXCSR default); NaN and out-of-range give INT32_MIN.
  static VI convert(VF f) { return _mm256_cvtps_epi32(f.v); }
  VI clamp_signed(int lo, int hi) const {
    return _mm256_min_epi32(_mm256_max_epi32(v, _mm256_set1_epi32(lo)), _mm256_set1_epi32(hi));
  }
  // The low byte of each of the first n lanes (values already in 0..255).
  void store_u8(uint8_t* p, int n) const {
    const __m256i w = _mm256_packus_epi32(v, v);                    // lanes 0-3, 0-3 | 4-7, 4-7 as u16
    const __m256i b = _mm256_packus_epi16(w, w);                    // bytes 0-3 .. | 4-7 ..
    const uint32_t lo = static_cast<uint32_t>(_mm256_extract_epi32(b, 0)), hi = static_cast<uint32_t>(_mm256_extract_epi32(b, 4));
    const uint64_t all = lo | (static_cast<uint64_t>(hi) << 32);
    if (n == N) {  // one 8-byte store; the byte loop made the raster's quantisation a quarter of MotionCNN's time
      std::memcpy(p, &all, 8);
      return;
    }
    for (int i = 0; i < n; ++i) p[i] = static_cast<uint8_t>(all >> (8 * i));
  }
};
inline VI operator+(VI a, VI b) { return _mm256_add_epi32(a.v, b.v); }
inline VI operator*(VI a, VI b) { return _mm256_mullo_epi32(a.v, b.v); }
inline VI operator^(VI a, VI b) { return _mm256_xor_si256(a.v, b.v); }
inline VI operator&(VI a, VI b) { return _mm256_and_si256(a.v, b.v); }
inline VI operator|(VI a, VI b) { return _mm256_or_si256(a.v, b.v); }

}  // namespace trajrobust::kernels::avx2
