// The int8 GEMM (kernels.h: gemm_u8s8) for every ISA, and its weight packing.
// The SIMD versions share one register-blocked driver (gemm_s8.inc), compiled
// three times under `#pragma GCC target` with each ISA's few primitives
// (`Ops`): load a 16-channel x 4-input weight block, add one broadcast
// 4-byte activation times it into an accumulator, and the fused epilogue.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/kernels_impl.h"
#include "kernels/target.h"

// GCC 12 warns about the intrinsics headers' own undefined-vector idiom.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace trajrobust::kernels {

namespace {

constexpr int kBlockN = 16, kBlockK = 4;

inline std::size_t row_at(const RowMap& strides, const RowMap& shape, int i) {
  if (shape.group == 0) return static_cast<std::size_t>(i) * strides.ld;
  return static_cast<std::size_t>(i / shape.group) * strides.group_stride + static_cast<std::size_t>(i % shape.group) * strides.ld;
}
inline bool row_kept(const RowMap& shape, int i) { return shape.group == 0 || i % shape.group < shape.valid; }

// The epilogue for one result (kernels.h: GemmOut), the definition the SIMD versions match bit for bit.
inline void epilogue_one(const GemmOut& o, const PackedS8& w, int i, int j, int32_t c, const int32_t* c_lo) {
  const std::size_t at = row_at(o.map, o.map, i) + static_cast<std::size_t>(j);
  if (o.kind == GemmOut::kS32) {
    static_cast<int32_t*>(o.data)[at] = c;
    return;
  }
  const int32_t cs = w.col_sum[static_cast<std::size_t>(j)];
  float v = std::fma(o.scale[j], static_cast<float>(c - o.a_zero * cs), o.bias ? o.bias[j] : 0.f);
  if (c_lo) v = std::fma(o.scale_lo[j], static_cast<float>(*c_lo - kLowZero * cs), v);
  if (o.accumulate && o.kind == GemmOut::kF32) v = v + static_cast<const float*>(o.data)[at];
  if (o.residual) {
    const std::size_t r_at = row_at(o.res_map, o.map, i) + static_cast<std::size_t>(j);
    v = std::fma(o.res_scale, static_cast<float>(static_cast<int32_t>(o.residual[r_at]) - o.res_zero), v);
    if (o.residual_lo) v = std::fma(o.res_scale_lo, static_cast<float>(static_cast<int32_t>(o.residual_lo[r_at]) - kLowZero), v);
  }
  if (o.relu) v = std::max(v, 0.f);
  if (o.kind == GemmOut::kF32) {
    static_cast<float*>(o.data)[at] = v;
    return;
  }
  const int32_t hi = std::clamp(convert_i32(v * o.out_inv_scale) + o.out_zero, 0, kMaxActivation);
  static_cast<uint8_t*>(o.data)[at] = static_cast<uint8_t>(hi);
  if (o.data_lo) {
    const float r = std::fma(-o.out_scale, static_cast<float>(hi - o.out_zero), v);
    o.data_lo[at] = static_cast<uint8_t>(std::clamp(convert_i32(r * o.out_inv_lo) + kLowZero, 0, kMaxActivation));
  }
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
      p.data[packed_index(p.k_pad, j, t)] = v;
      p.col_sum[static_cast<std::size_t>(j)] += v;
    }
  return p;
}

void gemm_u8s8_scalar(const GemmA& a, const PackedS8& w, const GemmOut& o) {
  const int k_tap = a.tap_first ? a.tap_k : w.k / a.taps;
  const auto dot = [&](const uint8_t* data, int i, int j) {
    int32_t acc = 0;
    const std::size_t at = a.group ? static_cast<std::size_t>(i / a.group) * a.group_stride + static_cast<std::size_t>(i % a.group) * a.row_stride
                                   : static_cast<std::size_t>(i) * a.row_stride;
    for (int t = 0; t < a.taps; ++t) {
      const uint8_t* row = data + at + (a.tap_offset ? a.tap_offset[t] : 0);
      const int first = a.tap_first ? a.tap_first[t] : t * k_tap;
      for (int q = 0; q < k_tap; ++q) acc += static_cast<int32_t>(row[q]) * packed_weight(w, j, first + q);
    }
    return acc;
  };
  for (int i = 0; i < a.m; ++i) {
    if (!row_kept(o.map, i)) continue;
    for (int j = 0; j < w.n; ++j) {
      const int32_t lo = a.lo ? dot(a.lo, i, j) : 0;
      epilogue_one(o, w, i, j, (a.acc_init ? a.acc_init[j] : 0) + dot(a.data, i, j), a.lo ? &lo : nullptr);
    }
  }
}

}  // namespace trajrobust::kernels

// ---- AVX-512 VNNI: vpdpbusd ----
TRAJROBUST_TARGET_PUSH("avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx2,fma")
namespace trajrobust::kernels::gemm_vnni {
#include "kernels/gemm_s8_avx512_ops.inc"
struct Ops : Avx512Ops {
  // Tile rows by blocks and digits; multiples of 3 (row bases go three rows apart).
  static constexpr int rows_for(int blocks, int digits) {
    return digits == 1 ? (blocks == 1 ? 24 : blocks == 2 ? 12 : blocks == 3 ? 9 : 6) : (blocks == 1 ? 12 : blocks == 2 ? 6 : 3);
  }
  static Acc dot(Acc acc, const uint8_t* a4, W w) { return _mm512_dpbusd_epi32(acc, broadcast4(a4), w); }
};
#include "kernels/gemm_s8_avx512_epilogue.inc"
#include "kernels/gemm_s8.inc"
}  // namespace trajrobust::kernels::gemm_vnni
TRAJROBUST_TARGET_POP()

// ---- AVX-512BW: vpmaddubsw + vpmaddwd ----
TRAJROBUST_TARGET_PUSH("avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")
namespace trajrobust::kernels::gemm_avx512 {
#include "kernels/gemm_s8_avx512_ops.inc"
struct Ops : Avx512Ops {
  static constexpr int rows_for(int blocks, int digits) { return digits == 1 ? (blocks <= 2 ? 12 : 6) : (blocks <= 2 ? 6 : 3); }
  static Acc dot(Acc acc, const uint8_t* a4, W w) {
    const __m512i t = _mm512_maddubs_epi16(broadcast4(a4), w);
    return _mm512_add_epi32(acc, _mm512_madd_epi16(t, _mm512_set1_epi16(1)));
  }
};
#include "kernels/gemm_s8_avx512_epilogue.inc"
#include "kernels/gemm_s8.inc"
}  // namespace trajrobust::kernels::gemm_avx512
TRAJROBUST_TARGET_POP()

// ---- AVX2: vpmaddubsw + vpmaddwd on two 8-lane halves ----
TRAJROBUST_TARGET_PUSH("avx2,fma")
namespace trajrobust::kernels::gemm_avx2 {
struct Ops {
  struct Acc {
    __m256i lo, hi;
  };
  using W = Acc;
  static constexpr int kMaxBlocks = 1;
  static constexpr int rows_for(int, int) { return 3; }
  static Acc zero() { return {_mm256_setzero_si256(), _mm256_setzero_si256()}; }
  static Acc load_acc(const int32_t* p) {
    return {_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)), _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + 8))};
  }
  static W load_w(const int8_t* p) {
    return {_mm256_load_si256(reinterpret_cast<const __m256i*>(p)), _mm256_load_si256(reinterpret_cast<const __m256i*>(p + 32))};
  }
  static Acc dot(Acc acc, const uint8_t* a4, W w) {
    int32_t v;
    std::memcpy(&v, a4, 4);
    const __m256i av = _mm256_set1_epi32(v), ones = _mm256_set1_epi16(1);
    acc.lo = _mm256_add_epi32(acc.lo, _mm256_madd_epi16(_mm256_maddubs_epi16(av, w.lo), ones));
    acc.hi = _mm256_add_epi32(acc.hi, _mm256_madd_epi16(_mm256_maddubs_epi16(av, w.hi), ones));
    return acc;
  }
};
// The epilogue on 16 channels through lane buffers; the arithmetic in 8-lane halves.
struct Chan {
  __m256i colsum_z[2], colsum_lo[2];
  __m256 scale[2], scale_lo[2], bias[2];
};
static Chan chan(const GemmOut& o, const PackedS8& w, int c0, int cols) {
  Chan ch;
  if (cols == 16) {  // a whole block: straight from the arrays (the lane buffers below cost a tenth of a MotionCNN forward)
    for (int h = 0; h < 2; ++h) {
      const __m256i cs = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(w.col_sum.data() + c0 + 8 * h));
      ch.colsum_z[h] = _mm256_mullo_epi32(_mm256_set1_epi32(o.a_zero), cs);
      ch.colsum_lo[h] = _mm256_mullo_epi32(_mm256_set1_epi32(kLowZero), cs);
      ch.scale[h] = o.scale ? _mm256_loadu_ps(o.scale + c0 + 8 * h) : _mm256_setzero_ps();
      ch.scale_lo[h] = o.scale_lo ? _mm256_loadu_ps(o.scale_lo + c0 + 8 * h) : _mm256_setzero_ps();
      ch.bias[h] = o.bias ? _mm256_loadu_ps(o.bias + c0 + 8 * h) : _mm256_setzero_ps();
    }
    return ch;
  }
  alignas(32) int32_t cz[16] = {}, cl[16] = {};
  alignas(32) float sc[16] = {}, sl[16] = {}, bi[16] = {};
  for (int l = 0; l < cols; ++l) {
    cz[l] = o.a_zero * w.col_sum[static_cast<std::size_t>(c0 + l)];
    cl[l] = kLowZero * w.col_sum[static_cast<std::size_t>(c0 + l)];
    if (o.scale) sc[l] = o.scale[c0 + l];
    if (o.scale_lo) sl[l] = o.scale_lo[c0 + l];
    if (o.bias) bi[l] = o.bias[c0 + l];
  }
  for (int h = 0; h < 2; ++h) {
    ch.colsum_z[h] = _mm256_load_si256(reinterpret_cast<const __m256i*>(cz + 8 * h));
    ch.colsum_lo[h] = _mm256_load_si256(reinterpret_cast<const __m256i*>(cl + 8 * h));
    ch.scale[h] = _mm256_load_ps(sc + 8 * h);
    ch.scale_lo[h] = _mm256_load_ps(sl + 8 * h);
    ch.bias[h] = _mm256_load_ps(bi + 8 * h);
  }
  return ch;
}
static void store(const Ops::Acc& acc, const Ops::Acc* lo, const GemmOut& o, const Chan& ch, int cols, void* out, const uint8_t* res,
                  uint8_t* out_lo, const uint8_t* res_lo) {
  const __m256i parts[2] = {acc.lo, acc.hi};
  if (o.kind == GemmOut::kS32) {
    alignas(32) int32_t tmp[16];
    _mm256_store_si256(reinterpret_cast<__m256i*>(tmp), acc.lo);
    _mm256_store_si256(reinterpret_cast<__m256i*>(tmp + 8), acc.hi);
    std::memcpy(out, tmp, static_cast<std::size_t>(cols) * 4);
    return;
  }
  const bool full = cols == 16;  // a whole block reads and writes in place; a partial one through lane buffers
  alignas(32) float f[16];
  alignas(32) int32_t q[16], ql[16];
  alignas(16) uint8_t rb[16] = {}, rl[16] = {};
  if (res && !full) std::memcpy(rb, res, static_cast<std::size_t>(cols));
  if (res_lo && !full) std::memcpy(rl, res_lo, static_cast<std::size_t>(cols));
  const uint8_t* rp = full ? res : rb;
  const uint8_t* rlp = full ? res_lo : rl;
  alignas(32) float prev[16] = {};
  const bool acc_f32 = o.accumulate && o.kind == GemmOut::kF32;
  if (acc_f32 && !full) std::memcpy(prev, out, static_cast<std::size_t>(cols) * 4);
  const float* pp = full ? static_cast<const float*>(out) : prev;
  const __m256i none = _mm256_setzero_si256(), top = _mm256_set1_epi32(kMaxActivation), zero = _mm256_set1_epi32(o.out_zero);
  for (int h = 0; h < 2; ++h) {
    __m256 v = _mm256_fmadd_ps(ch.scale[h], _mm256_cvtepi32_ps(_mm256_sub_epi32(parts[h], ch.colsum_z[h])), ch.bias[h]);
    if (lo) {
      const __m256i lp = h == 0 ? lo->lo : lo->hi;
      v = _mm256_fmadd_ps(ch.scale_lo[h], _mm256_cvtepi32_ps(_mm256_sub_epi32(lp, ch.colsum_lo[h])), v);
    }
    if (acc_f32) v = _mm256_add_ps(v, _mm256_loadu_ps(pp + 8 * h));
    if (res) {
      const __m256i r = _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(rp + 8 * h)));
      v = _mm256_fmadd_ps(_mm256_set1_ps(o.res_scale), _mm256_cvtepi32_ps(_mm256_sub_epi32(r, _mm256_set1_epi32(o.res_zero))), v);
      if (res_lo) {
        const __m256i r2 = _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(rlp + 8 * h)));
        v = _mm256_fmadd_ps(_mm256_set1_ps(o.res_scale_lo), _mm256_cvtepi32_ps(_mm256_sub_epi32(r2, _mm256_set1_epi32(kLowZero))), v);
      }
    }
    if (o.relu) v = _mm256_max_ps(v, _mm256_setzero_ps());
    if (o.kind == GemmOut::kF32) {
      _mm256_store_ps(f + 8 * h, v);
    } else {
      __m256i t = _mm256_add_epi32(_mm256_cvtps_epi32(_mm256_mul_ps(v, _mm256_set1_ps(o.out_inv_scale))), zero);
      t = _mm256_min_epi32(_mm256_max_epi32(t, none), top);
      _mm256_store_si256(reinterpret_cast<__m256i*>(q + 8 * h), t);
      if (out_lo) {
        const __m256 r = _mm256_fmadd_ps(_mm256_set1_ps(-o.out_scale), _mm256_cvtepi32_ps(_mm256_sub_epi32(t, zero)), v);
        __m256i l = _mm256_add_epi32(_mm256_cvtps_epi32(_mm256_mul_ps(r, _mm256_set1_ps(o.out_inv_lo))), _mm256_set1_epi32(kLowZero));
        l = _mm256_min_epi32(_mm256_max_epi32(l, none), top);
        _mm256_store_si256(reinterpret_cast<__m256i*>(ql + 8 * h), l);
      }
    }
  }
  if (o.kind == GemmOut::kF32) {
    std::memcpy(out, f, static_cast<std::size_t>(cols) * 4);
  } else if (full) {  // 16 lanes of 0..255 to 16 bytes
    const auto bytes = [](const int32_t* v) {
      const __m256i w = _mm256_packus_epi32(_mm256_load_si256(reinterpret_cast<const __m256i*>(v)),
                                            _mm256_load_si256(reinterpret_cast<const __m256i*>(v + 8)));  // 0-3 8-11 | 4-7 12-15
      const __m256i b = _mm256_permute4x64_epi64(_mm256_packus_epi16(w, w), 0x88);                          // 0-3 8-11 4-7 12-15 (x2)
      return _mm_shuffle_epi32(_mm256_castsi256_si128(b), 0xD8);                                            // 0-3 4-7 8-11 12-15
    };
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out), bytes(q));
    if (out_lo) _mm_storeu_si128(reinterpret_cast<__m128i*>(out_lo), bytes(ql));
  } else {
    uint8_t* d = static_cast<uint8_t*>(out);
    for (int l = 0; l < cols; ++l) d[l] = static_cast<uint8_t>(q[l]);
    if (out_lo)
      for (int l = 0; l < cols; ++l) out_lo[l] = static_cast<uint8_t>(ql[l]);
  }
}
// No specialised row loops: every output goes through `store`.
template <class RowsOut>
static bool fast_rows(const Ops::Acc*, const Ops::Acc*, const RowsOut&, const GemmOut&, const Chan&, int) {
  return false;
}
#include "kernels/gemm_s8.inc"
}  // namespace trajrobust::kernels::gemm_avx2
TRAJROBUST_TARGET_POP()

namespace trajrobust::kernels {
int gemm_tile_rows(Isa isa, int n, int digits) {
  switch (isa) {
    case Isa::kAvx512Vnni: return gemm_vnni::tile_rows(n, digits);
    case Isa::kAvx512: return gemm_avx512::tile_rows(n, digits);
    case Isa::kAvx2: return gemm_avx2::tile_rows(n, digits);
    case Isa::kScalar: break;
  }
  return 1;  // the reference computes row by row
}
void gemm_u8s8_avx512vnni(const GemmA& a, const PackedS8& w, const GemmOut& o) { gemm_vnni::gemm(a, w, o); }
void gemm_u8s8_avx512(const GemmA& a, const PackedS8& w, const GemmOut& o) { gemm_avx512::gemm(a, w, o); }
void gemm_u8s8_avx2(const GemmA& a, const PackedS8& w, const GemmOut& o) { gemm_avx2::gemm(a, w, o); }
}  // namespace trajrobust::kernels
