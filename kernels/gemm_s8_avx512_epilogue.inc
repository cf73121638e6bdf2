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
// An accumulator row as f32: scale x (sum - zero-point column sum) + bias,
// then the low digit's share (`lo`: its accumulator; null: one digit).
inline __m512 dequantise(__m512i hi, const __m512i* lo, const Chan& ch) {
  const __m512 v = _mm512_fmadd_ps(ch.scale, _mm512_cvtepi32_ps(_mm512_sub_epi32(hi, ch.colsum_z)), ch.bias);
  return lo ? _mm512_fmadd_ps(ch.scale_lo, _mm512_cvtepi32_ps(_mm512_sub_epi32(*lo, ch.colsum_lo)), v) : v;
}

// The s32 and f32 outputs (the u8 ones all go through u8_rows, fast_rows below).
// `lo`: the low digit's accumulator (null: one digit); res / res_lo: the
// residual's digits (f32 outputs with a residual).
inline void store(__m512i acc, const __m512i* lo, const GemmOut& o, const Chan& ch, int, void* out, const uint8_t* res,
                  uint8_t*, const uint8_t* res_lo) {
  if (o.kind == GemmOut::kS32) {
    _mm512_mask_storeu_epi32(out, ch.mask, acc);
    return;
  }
  __m512 v = dequantise(acc, lo, ch);
  if (o.accumulate) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(ch.mask, out));
  if (res) {
    const __m512i r = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, res));
    v = _mm512_fmadd_ps(_mm512_set1_ps(o.res_scale), _mm512_cvtepi32_ps(_mm512_sub_epi32(r, _mm512_set1_epi32(o.res_zero))), v);
    if (res_lo) {
      const __m512i rl = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, res_lo));
      v = _mm512_fmadd_ps(_mm512_set1_ps(o.res_scale_lo), _mm512_cvtepi32_ps(_mm512_sub_epi32(rl, _mm512_set1_epi32(kLowZero))), v);
    }
  }
  if (o.relu) v = _mm512_max_ps(v, _mm512_setzero_ps());
  _mm512_mask_storeu_ps(out, ch.mask, v);
}

// The u8 epilogue over a tile's rows with its choices fixed at compile time,
// the constants built once per block: the same operations in the same order as
// the other ISAs' u8 epilogue (so the same bytes).
// Lo: a two-digit input; Res: 0 none, 1 a residual, 2 with its low digit.
template <bool Lo, int Res, bool OutLo, bool Relu, class RowsOut>
void u8_rows(const __m512i* hi, const __m512i* lo, const RowsOut& ro, const GemmOut& o, const Chan& ch, int c0) {
  const __m512 res_scale = _mm512_set1_ps(o.res_scale), res_scale_lo = _mm512_set1_ps(o.res_scale_lo);
  const __m512 inv_scale = _mm512_set1_ps(o.out_inv_scale), minus_scale = _mm512_set1_ps(-o.out_scale), inv_lo = _mm512_set1_ps(o.out_inv_lo);
  const __m512i res_zero = _mm512_set1_epi32(o.res_zero), low_zero = _mm512_set1_epi32(kLowZero), zero = _mm512_set1_epi32(o.out_zero),
                top = _mm512_set1_epi32(kMaxActivation), none = _mm512_setzero_si512();
  uint8_t* out = static_cast<uint8_t*>(o.data) + c0;
  const std::ptrdiff_t out_lo = OutLo ? o.data_lo - static_cast<uint8_t*>(o.data) : 0;
  const uint8_t* res = Res ? o.residual + c0 : nullptr;
  const std::ptrdiff_t res_lo = Res == 2 ? o.residual_lo - o.residual : 0;
  for (int k = 0; k < ro.n; ++k) {
    const int r = ro.row[k];
    __m512 v = dequantise(hi[r], Lo ? &lo[r] : nullptr, ch);
    if constexpr (Res != 0) {
      const uint8_t* rp = res + ro.res_at[k];
      const __m512i rv = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, rp));
      v = _mm512_fmadd_ps(res_scale, _mm512_cvtepi32_ps(_mm512_sub_epi32(rv, res_zero)), v);
      if constexpr (Res == 2) {
        const __m512i rl = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(ch.mask, rp + res_lo));
        v = _mm512_fmadd_ps(res_scale_lo, _mm512_cvtepi32_ps(_mm512_sub_epi32(rl, low_zero)), v);
      }
    }
    if constexpr (Relu) v = _mm512_max_ps(v, _mm512_setzero_ps());
    uint8_t* op = out + ro.out_at[k];
    __m512i q = _mm512_add_epi32(_mm512_cvtps_epi32(_mm512_mul_ps(v, inv_scale)), zero);
    q = _mm512_min_epi32(_mm512_max_epi32(q, none), top);
    _mm_mask_storeu_epi8(op, ch.mask, _mm512_cvtepi32_epi8(q));
    if constexpr (OutLo) {
      const __m512 rem = _mm512_fmadd_ps(minus_scale, _mm512_cvtepi32_ps(_mm512_sub_epi32(q, zero)), v);
      __m512i l = _mm512_add_epi32(_mm512_cvtps_epi32(_mm512_mul_ps(rem, inv_lo)), low_zero);
      l = _mm512_min_epi32(_mm512_max_epi32(l, none), top);
      _mm_mask_storeu_epi8(op + out_lo, ch.mask, _mm512_cvtepi32_epi8(l));
    }
  }
}

template <bool Lo, int Res, class RowsOut>
void u8_rows_by(bool out_lo, bool relu, const __m512i* hi, const __m512i* lo, const RowsOut& ro, const GemmOut& o, const Chan& ch, int c0) {
  if (out_lo) relu ? u8_rows<Lo, Res, true, true>(hi, lo, ro, o, ch, c0) : u8_rows<Lo, Res, true, false>(hi, lo, ro, o, ch, c0);
  else relu ? u8_rows<Lo, Res, false, true>(hi, lo, ro, o, ch, c0) : u8_rows<Lo, Res, false, false>(hi, lo, ro, o, ch, c0);
}

// The f32 outputs without a residual (the LSTM's gates, MultiPath++'s
// layers) over a tile's rows: `store`'s operations in its order, with the
// choices fixed at compile time.
template <bool Lo, bool Accumulate, bool Relu, class RowsOut>
void f32_rows(const __m512i* hi, const __m512i* lo, const RowsOut& ro, const GemmOut& o, const Chan& ch, int c0) {
  float* out = static_cast<float*>(o.data) + c0;
  for (int k = 0; k < ro.n; ++k) {
    const int r = ro.row[k];
    float* op = out + ro.out_at[k];
    __m512 v = dequantise(hi[r], Lo ? &lo[r] : nullptr, ch);
    if constexpr (Accumulate) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(ch.mask, op));
    if constexpr (Relu) v = _mm512_max_ps(v, _mm512_setzero_ps());
    _mm512_mask_storeu_ps(op, ch.mask, v);
  }
}

template <bool Lo, class RowsOut>
void f32_rows_by(bool accumulate, bool relu, const __m512i* hi, const __m512i* lo, const RowsOut& ro, const GemmOut& o, const Chan& ch,
                 int c0) {
  if (accumulate) relu ? f32_rows<Lo, true, true>(hi, lo, ro, o, ch, c0) : f32_rows<Lo, true, false>(hi, lo, ro, o, ch, c0);
  else relu ? f32_rows<Lo, false, true>(hi, lo, ro, o, ch, c0) : f32_rows<Lo, false, false>(hi, lo, ro, o, ch, c0);
}

// The u8 outputs (every convolution's) through u8_rows, the f32 ones without a
// residual through f32_rows; false (s32, f32 with a residual): use `store`.
template <class RowsOut>
bool fast_rows(const __m512i* hi, const __m512i* lo, const RowsOut& ro, const GemmOut& o, const Chan& ch, int c0) {
  if (o.kind == GemmOut::kF32 && !o.residual) {
    lo ? f32_rows_by<true>(o.accumulate, o.relu, hi, lo, ro, o, ch, c0) : f32_rows_by<false>(o.accumulate, o.relu, hi, lo, ro, o, ch, c0);
    return true;
  }
  if (o.kind != GemmOut::kU8) return false;
  const int res = o.residual ? (o.residual_lo ? 2 : 1) : 0;
  const bool out_lo = o.data_lo != nullptr;
  if (lo) {
    if (res == 0) u8_rows_by<true, 0>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
    else if (res == 1) u8_rows_by<true, 1>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
    else u8_rows_by<true, 2>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
  } else {
    if (res == 0) u8_rows_by<false, 0>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
    else if (res == 1) u8_rows_by<false, 1>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
    else u8_rows_by<false, 2>(out_lo, o.relu, hi, lo, ro, o, ch, c0);
  }
  return true;
}
