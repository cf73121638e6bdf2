// The register-blocked driver of gemm_u8s8, included by gemm_s8.cpp inside
// each ISA's target region after that ISA's `Ops` (weight load, 4-byte dot)
// and its epilogue (`chan`, `store`).
//
// A tile is MR rows x NR blocks of 16 channels (x D digits): MR x NR x D
// accumulators stay in registers over the whole K; each step loads NR weight
// vectors and broadcasts one 4-byte activation per row and digit. Rows are
// addressed from bases three rows apart, so each broadcast is one load with a
// [base + stride * {0,1,2}] address. Channel groups are the outer loop, so a
// group's weights stay in L1 while the rows stream past.

namespace {

constexpr int kStep = 4;            // inputs per dot
constexpr int kBlockBytes = 16 * 4;  // one 16-channel x 4-input weight block

struct Prep {
  int32_t off[kMaxTaps];
  int taps = 1, kq_tap = 0;
  std::size_t w_stride = 0;  // bytes between 16-channel blocks
};

// `base`: row i0's first byte; `lo_delta`: where the low digit is relative to it (D == 2).
template <int D, int MR, int NR>
inline void tile(const uint8_t* base, std::ptrdiff_t lo_delta, std::size_t rs, const PackedS8& w, const GemmOut& o, const Prep& p,
                 int i0, int rows, int nb0) {
  typename Ops::Acc acc[D][MR][NR];
#pragma GCC unroll 2
  for (int d = 0; d < D; ++d)
#pragma GCC unroll 24
    for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
      for (int j = 0; j < NR; ++j) acc[d][r][j] = Ops::zero();
  const int8_t* wb = w.data.data() + static_cast<std::size_t>(nb0) * p.w_stride;
  for (int t = 0; t < p.taps; ++t) {
    constexpr int kBases = (MR + 2) / 3;
    const uint8_t* q[kBases];
#pragma GCC unroll 8
    for (int b = 0; b < kBases; ++b) q[b] = base + p.off[t] + static_cast<std::size_t>(3 * b) * rs;
    for (int kq = 0; kq < p.kq_tap; ++kq, wb += kBlockBytes) {
      typename Ops::W b[NR];
#pragma GCC unroll 4
      for (int j = 0; j < NR; ++j) b[j] = Ops::load_w(wb + static_cast<std::size_t>(j) * p.w_stride);
#pragma GCC unroll 24
      for (int r = 0; r < MR; ++r) {
        const uint8_t* ar = q[r / 3] + static_cast<std::size_t>(r % 3) * rs;
#pragma GCC unroll 2
        for (int d = 0; d < D; ++d)
#pragma GCC unroll 4
          for (int j = 0; j < NR; ++j) acc[d][r][j] = Ops::dot(acc[d][r][j], d == 0 ? ar : ar + lo_delta, b[j]);
      }
#pragma GCC unroll 8
      for (int b = 0; b < kBases; ++b) q[b] += kStep;
    }
  }
  const bool u8 = o.kind == GemmOut::kU8, f32 = o.kind == GemmOut::kF32;
  const std::size_t elem = u8 ? 1 : 4;
  const std::ptrdiff_t out_lo = o.data_lo ? o.data_lo - static_cast<uint8_t*>(o.data) : 0;
  const std::ptrdiff_t res_lo = o.residual_lo ? o.residual_lo - o.residual : 0;
  // The rows' output and residual offsets, from one division per tile (row_at's, incrementally).
  std::size_t out_at[MR], res_at[MR];
  bool kept[MR];
  {
    const int g = o.map.group;
    int gi = g ? i0 / g : 0, gr = g ? i0 % g : i0;
    for (int r = 0; r < MR; ++r) {
      kept[r] = r < rows && (g == 0 || gr < o.map.valid);
      out_at[r] = g ? static_cast<std::size_t>(gi) * o.map.group_stride + static_cast<std::size_t>(gr) * o.map.ld
                    : static_cast<std::size_t>(gr) * o.map.ld;
      res_at[r] = g ? static_cast<std::size_t>(gi) * o.res_map.group_stride + static_cast<std::size_t>(gr) * o.res_map.ld
                    : static_cast<std::size_t>(gr) * o.res_map.ld;
      if (g && ++gr == g) gr = 0, ++gi;
      else if (!g) ++gr;
    }
  }
#pragma GCC unroll 4
  for (int j = 0; j < NR; ++j) {
    const int c0 = (nb0 + j) * 16, cols = std::min(16, w.n - c0);
    if (cols <= 0) break;
    const auto ch = chan(o, w, c0, cols);
#pragma GCC unroll 24
    for (int r = 0; r < MR; ++r) {
      if (!kept[r]) continue;
      char* out = static_cast<char*>(o.data) + (out_at[r] + static_cast<std::size_t>(c0)) * elem;
      const uint8_t* res = (f32 || u8) && o.residual ? o.residual + res_at[r] + static_cast<std::size_t>(c0) : nullptr;
      store(acc[0][r][j], D == 2 ? &acc[D - 1][r][j] : nullptr, o, ch, cols, out, res,
            u8 && o.data_lo ? reinterpret_cast<uint8_t*>(out) + out_lo : nullptr, res && o.residual_lo ? res + res_lo : nullptr);
    }
  }
}

// All row tiles of one channel group of NR blocks.
template <int D, int NR>
void group(const GemmA& a, const PackedS8& w, const GemmOut& o, const Prep& p, int nb0) {
  constexpr int MR = Ops::rows_for(NR) / D;
  const std::size_t rs = a.row_stride;
  const std::ptrdiff_t lo_delta = D == 2 ? a.lo - a.data : 0;
  int i0 = 0;
  for (; i0 + MR <= a.m; i0 += MR) tile<D, MR, NR>(a.data + static_cast<std::size_t>(i0) * rs, lo_delta, rs, w, o, p, i0, MR, nb0);
  if (i0 == a.m) return;
  const int rows = a.m - i0;
  if (a.taps > 1) {  // the caller keeps gemm_readable_rows(m) rows readable
    tile<D, MR, NR>(a.data + static_cast<std::size_t>(i0) * rs, lo_delta, rs, w, o, p, i0, rows, nb0);
    return;
  }
  // The last rows through a zeroed copy (low digits after the high ones), so nothing past row m is read.
  const std::size_t kb = static_cast<std::size_t>(w.k_pad);
  thread_local AlignedVector<uint8_t> scratch;
  scratch.assign(kb * MR * D, 0);
  for (int r = 0; r < rows; ++r) {
    std::memcpy(scratch.data() + r * kb, a.data + static_cast<std::size_t>(i0 + r) * rs, kb);
    if (D == 2) std::memcpy(scratch.data() + (MR + r) * kb, a.lo + static_cast<std::size_t>(i0 + r) * rs, kb);
  }
  tile<D, MR, NR>(scratch.data(), static_cast<std::ptrdiff_t>(MR * kb), kb, w, o, p, i0, rows, nb0);
}

template <int D>
void gemm_digits(const GemmA& a, const PackedS8& w, const GemmOut& o, const Prep& p) {
  const int blocks = w.n_pad / 16;
  // Balanced groups of at most kMaxBlocks blocks (96 channels: 3 + 3, not 4 + 2).
  const int groups = (blocks + Ops::kMaxBlocks - 1) / Ops::kMaxBlocks;
  int nb0 = 0;
  for (int g = 0; g < groups; ++g) {
    const int size = (blocks - nb0) / (groups - g);
    switch (size) {
      case 1: group<D, 1>(a, w, o, p, nb0); break;
      case 2: if constexpr (Ops::kMaxBlocks >= 2) group<D, 2>(a, w, o, p, nb0); break;
      case 3: if constexpr (Ops::kMaxBlocks >= 3) group<D, 3>(a, w, o, p, nb0); break;
      default: if constexpr (Ops::kMaxBlocks >= 4) group<D, 4>(a, w, o, p, nb0); break;
    }
    nb0 += size;
  }
}

void gemm(const GemmA& a, const PackedS8& w, const GemmOut& o) {
  if (a.m <= 0 || w.n <= 0) return;
  Prep p;
  p.taps = a.taps;
  for (int t = 0; t < a.taps; ++t) p.off[t] = a.tap_offset ? a.tap_offset[t] : 0;
  p.kq_tap = (a.taps > 1 ? w.k / a.taps : w.k_pad) / kStep;
  p.w_stride = static_cast<std::size_t>(w.k_pad / kStep) * kBlockBytes;
  if (a.lo) gemm_digits<2>(a, w, o, p);
  else gemm_digits<1>(a, w, o, p);
}

}  // namespace
