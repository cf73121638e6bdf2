// The AVX-512 epilogue of gemm_u8s8 on 16 channels (kernels.h: GemmOut), shared
// by the VNNI and BW versions; included into their Ops-defining namespaces.
struct Chan {
  __m512i colsum_z;
  __m512 scale, bias;
  __mmask16 mask;
};
inline Chan chan(const GemmOut& o, const PackedS8& w, int c0, int cols) {
  Chan ch;
  ch.mask = static_cast<__mmask16>((1u << cols) - 1u);
  ch.colsum_z = _mm512_mullo_epi32(_mm512_set1_epi32(o.a_zero), _mm512_maskz_loadu_epi32(ch.mask, w.col_sum.data() + c0));
  ch.scale = o.scale ? _mm512_maskz_loadu_ps(ch.mask, o.scale + c0) : _mm512_setzero_ps();
  ch.bias = o.bias ? _mm512_maskz_loadu_ps(ch.mask, o.bias + c0) : _mm512_setzero_ps();
  return ch;
}
inline void store(__m512i acc, const GemmOut& o, const Chan& ch, int, void* out, const uint8_t* res) {
  if (o.kind == GemmOut::kS32) {
    _mm512_mask_storeu_epi32(out, ch.mask, acc);
    return;
  }
  __m512 v = _mm512_fmadd_ps(ch.scale, _mm512_cvtepi32_ps(_mm512_sub_epi32(acc, ch.colsum_z)), ch.bias);
  if (o.accumulate && o.kind == GemmOut::kF32) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(ch.mask, out));
  if (res) {
    const __m512i r = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, res));
    v = _mm512_fmadd_ps(_mm512_set1_ps(o.res_scale), _mm512_cvtepi32_ps(_mm512_sub_epi32(r, _mm512_set1_epi32(o.res_zero))), v);
  }
  if (o.relu) v = _mm512_max_ps(v, _mm512_setzero_ps());
  if (o.kind == GemmOut::kF32) {
    _mm512_mask_storeu_ps(out, ch.mask, v);
    return;
  }
  __m512i q = _mm512_add_epi32(_mm512_cvtps_epi32(_mm512_mul_ps(v, _mm512_set1_ps(o.out_inv_scale))), _mm512_set1_epi32(o.out_zero));
  q = _mm512_min_epi32(_mm512_max_epi32(q, _mm512_setzero_si512()), _mm512_set1_epi32(kMaxActivation));
  _mm_mask_storeu_epi8(out, ch.mask, _mm512_cvtepi32_epi8(q));
}
