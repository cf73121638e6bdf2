// The int8 GEMM (kernels.h: gemm_u8s8) for every ISA, and its weight packing.
// Each SIMD version is compiled for its ISA by a function target attribute
// and only ever called through the kernel table.
#include <immintrin.h>

#include <algorithm>
#include <cstring>

#include "kernels/kernels_impl.h"

namespace trajrobust::kernels {

namespace {

constexpr int kBlockN = 16, kBlockK = 4;
constexpr int kRows = 4;  // activation rows per pass: each weight block loaded once per 4 rows

inline const int8_t* block(const PackedS8& w, int nb, int kq) {
  return w.data.data() + (static_cast<std::size_t>(nb) * (w.k_pad / kBlockK) + static_cast<std::size_t>(kq)) * (kBlockN * kBlockK);
}

// Four activations a[t .. t+3] as one little-endian word, zero past k.
inline uint32_t quad(const uint8_t* a, int t, int k) {
  if (t + kBlockK <= k) {
    uint32_t v;
    std::memcpy(&v, a + t, 4);
    return v;
  }
  uint32_t v = 0;
  for (int i = 0; t + i < k; ++i) v |= static_cast<uint32_t>(a[t + i]) << (8 * i);
  return v;
}

}  // namespace

PackedS8 pack_s8(const int8_t* w, int n, int k) {
  PackedS8 p;
  p.n = n;
  p.k = k;
  p.n_pad = (n + kBlockN - 1) / kBlockN * kBlockN;
  p.k_pad = (k + kBlockK - 1) / kBlockK * kBlockK;
  p.data.assign(static_cast<std::size_t>(p.n_pad) * p.k_pad, 0);
  p.col_sum.assign(static_cast<std::size_t>(n), 0);
  for (int j = 0; j < n; ++j)
    for (int t = 0; t < k; ++t) {
      const int8_t v = w[static_cast<std::size_t>(j) * k + t];
      const std::size_t at = (static_cast<std::size_t>(j / kBlockN) * (p.k_pad / kBlockK) + static_cast<std::size_t>(t / kBlockK)) *
                                 (kBlockN * kBlockK) +
                             static_cast<std::size_t>(j % kBlockN) * kBlockK + static_cast<std::size_t>(t % kBlockK);
      p.data[at] = v;
      p.col_sum[static_cast<std::size_t>(j)] += v;
    }
  return p;
}

void gemm_u8s8_scalar(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc) {
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < w.n; ++j) {
      int32_t acc = 0;
      const int nb = j / kBlockN, lane = j % kBlockN;
      for (int t = 0; t < w.k; ++t)
        acc += static_cast<int32_t>(a[static_cast<std::size_t>(i) * lda + t]) *
               block(w, nb, t / kBlockK)[lane * kBlockK + t % kBlockK];
      c[static_cast<std::size_t>(i) * ldc + j] = acc;
    }
}

// One row tile (up to kRows rows) by one 16-channel block, for the three SIMD
// paths; `Dot` adds one 4-input step of 16 channels into an accumulator.
#define TRAJROBUST_GEMM_BODY(VEC, ZERO, DOT, STORE_FULL, STORE_PART)                                              \
  const int kq_count = w.k_pad / kBlockK;                                                                         \
  for (int i0 = 0; i0 < m; i0 += kRows) {                                                                         \
    const int rows = std::min(kRows, m - i0);                                                                     \
    for (int nb = 0; nb < w.n_pad / kBlockN; ++nb) {                                                              \
      VEC acc[kRows];                                                                                             \
      for (int r = 0; r < kRows; ++r) acc[r] = ZERO;                                                              \
      for (int kq = 0; kq < kq_count; ++kq) {                                                                     \
        const int8_t* b = block(w, nb, kq);                                                                       \
        for (int r = 0; r < rows; ++r) DOT(acc[r], quad(a + static_cast<std::size_t>(i0 + r) * lda, kq * kBlockK, w.k), b); \
      }                                                                                                           \
      const int cols = std::min(kBlockN, w.n - nb * kBlockN);                                                     \
      for (int r = 0; r < rows; ++r) {                                                                            \
        int32_t* out = c + static_cast<std::size_t>(i0 + r) * ldc + static_cast<std::size_t>(nb) * kBlockN;       \
        if (cols == kBlockN) STORE_FULL(out, acc[r]);                                                             \
        else STORE_PART(out, acc[r], cols);                                                                       \
      }                                                                                                           \
    }                                                                                                             \
  }

namespace {

struct V512 {
  __m512i v;
};
struct V256x2 {
  __m256i lo, hi;
};

__attribute__((target("avx512f,avx512bw,avx512vnni"))) inline void dot_vnni(V512& acc, uint32_t a4, const int8_t* b) {
  acc.v = _mm512_dpbusd_epi32(acc.v, _mm512_set1_epi32(static_cast<int>(a4)), _mm512_loadu_si512(b));
}

__attribute__((target("avx512f,avx512bw"))) inline void dot_avx512(V512& acc, uint32_t a4, const int8_t* b) {
  const __m512i t = _mm512_maddubs_epi16(_mm512_set1_epi32(static_cast<int>(a4)), _mm512_loadu_si512(b));
  acc.v = _mm512_add_epi32(acc.v, _mm512_madd_epi16(t, _mm512_set1_epi16(1)));
}

__attribute__((target("avx2,fma"))) inline void dot_avx2(V256x2& acc, uint32_t a4, const int8_t* b) {
  const __m256i av = _mm256_set1_epi32(static_cast<int>(a4)), ones = _mm256_set1_epi16(1);
  const __m256i lo = _mm256_maddubs_epi16(av, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b)));
  const __m256i hi = _mm256_maddubs_epi16(av, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b + 32)));
  acc.lo = _mm256_add_epi32(acc.lo, _mm256_madd_epi16(lo, ones));
  acc.hi = _mm256_add_epi32(acc.hi, _mm256_madd_epi16(hi, ones));
}

__attribute__((target("avx512f"))) inline void store512(int32_t* out, const V512& v) { _mm512_storeu_si512(out, v.v); }
__attribute__((target("avx512f"))) inline void store512_part(int32_t* out, const V512& v, int cols) {
  _mm512_mask_storeu_epi32(out, static_cast<__mmask16>((1u << cols) - 1u), v.v);
}
__attribute__((target("avx2"))) inline void store256x2(int32_t* out, const V256x2& v) {
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), v.lo);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + 8), v.hi);
}
__attribute__((target("avx2"))) inline void store256x2_part(int32_t* out, const V256x2& v, int cols) {
  alignas(32) int32_t tmp[kBlockN];
  _mm256_store_si256(reinterpret_cast<__m256i*>(tmp), v.lo);
  _mm256_store_si256(reinterpret_cast<__m256i*>(tmp + 8), v.hi);
  std::memcpy(out, tmp, static_cast<std::size_t>(cols) * sizeof(int32_t));
}

}  // namespace

__attribute__((target("avx512f,avx512bw,avx512vnni"))) void gemm_u8s8_avx512vnni(const uint8_t* a, std::size_t lda, int m,
                                                                                  const PackedS8& w, int32_t* c, std::size_t ldc) {
  TRAJROBUST_GEMM_BODY(V512, V512{_mm512_setzero_si512()}, dot_vnni, store512, store512_part)
}

__attribute__((target("avx512f,avx512bw"))) void gemm_u8s8_avx512(const uint8_t* a, std::size_t lda, int m, const PackedS8& w,
                                                                  int32_t* c, std::size_t ldc) {
  TRAJROBUST_GEMM_BODY(V512, V512{_mm512_setzero_si512()}, dot_avx512, store512, store512_part)
}

__attribute__((target("avx2,fma"))) void gemm_u8s8_avx2(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c,
                                                        std::size_t ldc) {
  TRAJROBUST_GEMM_BODY(V256x2, (V256x2{_mm256_setzero_si256(), _mm256_setzero_si256()}), dot_avx2, store256x2, store256x2_part)
}

#undef TRAJROBUST_GEMM_BODY

}  // namespace trajrobust::kernels
