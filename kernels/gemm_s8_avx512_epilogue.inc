// The AVX-512 epilogue of gemm_u8s8 on 16 channels (kernels.h: GemmOut), shared
// by the VNNI and BW versions; included into their Ops-defining namespaces.
struct Chan {
  __m512i colsum_z, colsum_lo;
  __m512 scale, scale_lo, bias;
  __mmask16 mask;
};
inline Chan chan(const GemmOut& o, const PackedS8& w, int c0, int cols) {
  Chan ch;
  ch.mask = static_cast<__mmask16>((1u << cols) - 1u);
  const __m512i cs = _mm512_maskz_loadu_epi32(ch.mask, w.col_sum.data() + c0);
  ch.colsum_z = _mm512_mullo_epi32(_mm512_set1_epi32(o.a_zero), cs);
  ch.colsum_lo = _mm512_mullo_epi32(_mm512_set1_epi32(kLowZero), cs);
  ch.scale = o.scale ? _mm512_maskz_loadu_ps(ch.mask, o.scale + c0) : _mm512_setzero_ps();
  ch.scale_lo = o.scale_lo ? _mm512_maskz_loadu_ps(ch.mask, o.scale_lo + c0) : _mm512_setzero_ps();
  ch.bias = o.bias ? _mm512_maskz_loadu_ps(ch.mask, o.bias + c0) : _mm512_setzero_ps();
  return ch;
}
// `lo`: the low digit's accumulator (null: one digit); out_lo / res_lo: the low digits' addresses.
inline void store(__m512i acc, const __m512i* lo, const GemmOut& o, const Chan& ch, int, void* out, const uint8_t* res,
                  uint8_t* out_lo, const uint8_t* res_lo) {
  if (o.kind == GemmOut::kS32) {
    _mm512_mask_storeu_epi32(out, ch.mask, acc);
    return;
  }
  __m512 v = _mm512_fmadd_ps(ch.scale, _mm512_cvtepi32_ps(_mm512_sub_epi32(acc, ch.colsum_z)), ch.bias);
  if (lo) v = _mm512_fmadd_ps(ch.scale_lo, _mm512_cvtepi32_ps(_mm512_sub_epi32(*lo, ch.colsum_lo)), v);
  if (o.accumulate && o.kind == GemmOut::kF32) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(ch.mask, out));
  if (res) {
    const __m512i r = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, res));
    v = _mm512_fmadd_ps(_mm512_set1_ps(o.res_scale), _mm512_cvtepi32_ps(_mm512_sub_epi32(r, _mm512_set1_epi32(o.res_zero))), v);
    if (res_lo) {
      const __m512i rl = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, res_lo));
      v = _mm512_fmadd_ps(_mm512_set1_ps(o.res_scale_lo), _mm512_cvtepi32_ps(_mm512_sub_epi32(rl, _mm512_set1_epi32(kLowZero))), v);
    }
  }
  if (o.relu) v = _mm512_max_ps(v, _mm512_setzero_ps());
  if (o.kind == GemmOut::kF32) {
    _mm512_mask_storeu_ps(out, ch.mask, v);
    return;
  }
  const __m512i zero = _mm512_set1_epi32(o.out_zero), top = _mm512_set1_epi32(kMaxActivation), none = _mm512_setzero_si512();
  __m512i q = _mm512_add_epi32(_mm512_cvtps_epi32(_mm512_mul_ps(v, _mm512_set1_ps(o.out_inv_scale))), zero);
  q = _mm512_min_epi32(_mm512_max_epi32(q, none), top);
  _mm_mask_storeu_epi8(out, ch.mask, _mm512_cvtepi32_epi8(q));
  if (out_lo) {
    const __m512 r = _mm512_fmadd_ps(_mm512_set1_ps(-o.out_scale), _mm512_cvtepi32_ps(_mm512_sub_epi32(q, zero)), v);
    __m512i l = _mm512_add_epi32(_mm512_cvtps_epi32(_mm512_mul_ps(r, _mm512_set1_ps(o.out_inv_lo))), _mm512_set1_epi32(kLowZero));
    l = _mm512_min_epi32(_mm512_max_epi32(l, none), top);
    _mm_mask_storeu_epi8(out_lo, ch.mask, _mm512_cvtepi32_epi8(l));
  }
}
