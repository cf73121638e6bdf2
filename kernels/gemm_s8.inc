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
constexpr int kMaxTileRows = 24;     // the tallest tile (Ops::rows_for)

struct Prep {
  int32_t off[kMaxTaps];
  int32_t step[kMaxTaps];  // where tap t's weights start in each block, in 4-input steps
  int taps = 1, kq_tap = 0;
  std::size_t w_stride = 0;  // bytes between 16-channel blocks
  const int32_t* init = nullptr;  // GemmA::acc_init
};

// The rows a tile reads: row i at data + (i / group) * group_stride + (i % group) * rs.
struct Rows {
  const uint8_t* data;
  std::size_t rs;
  int group;
  std::size_t group_stride;
  std::ptrdiff_t lo_delta;  // where the low digit is relative to `data` (D == 2)
  const uint8_t* at(int i) const {
    return group ? data + static_cast<std::size_t>(i / group) * group_stride + static_cast<std::size_t>(i % group) * rs
                 : data + static_cast<std::size_t>(i) * rs;
  }
};

// The tile rows an epilogue writes (the map's kept rows), with their output
// and residual offsets.
struct RowsOut {
  int n = 0;
  int row[kMaxTileRows];
  std::size_t out_at[kMaxTileRows], res_at[kMaxTileRows];
};

// The epilogue of one 16-channel block over a tile's rows: the ISA's
// specialised loop where it has one for this output (fast_rows), else its
// general `store` row by row.
template <class Acc>
void store_rows(const Acc* hi, const Acc* lo, const RowsOut& ro, const GemmOut& o, const PackedS8& w, int c0, int cols) {
  const auto ch = chan(o, w, c0, cols);
  if (fast_rows(hi, lo, ro, o, ch, c0)) return;
  const bool u8 = o.kind == GemmOut::kU8, f32 = o.kind == GemmOut::kF32;
  const std::size_t elem = u8 ? 1 : 4;
  const std::ptrdiff_t out_lo = o.data_lo ? o.data_lo - static_cast<uint8_t*>(o.data) : 0;
  const std::ptrdiff_t res_lo = o.residual_lo ? o.residual_lo - o.residual : 0;
  for (int k = 0; k < ro.n; ++k) {
    const int r = ro.row[k];
    char* out = static_cast<char*>(o.data) + (ro.out_at[k] + static_cast<std::size_t>(c0)) * elem;
    const uint8_t* res = (f32 || u8) && o.residual ? o.residual + ro.res_at[k] + static_cast<std::size_t>(c0) : nullptr;
    store(hi[r], lo ? &lo[r] : nullptr, o, ch, cols, out, res, u8 && o.data_lo ? reinterpret_cast<uint8_t*>(out) + out_lo : nullptr,
          res && o.residual_lo ? res + res_lo : nullptr);
  }
}

// Output rows i0 .. i0 + rows, read from source rows src0 .. (src0 == i0 but for the tail copy).
template <int D, int MR, int NR>
inline void tile(const Rows& src, int src0, const PackedS8& w, const GemmOut& out_spec, const Prep& p, int i0, int rows, int nb0) {
  static_assert(MR % 3 == 0, "row bases go three rows apart");
  static_assert(MR <= kMaxTileRows, "RowsOut holds kMaxTileRows rows");
  const GemmOut o = out_spec;  // a local copy: the stores below cannot alias it
  const std::size_t rs = src.rs;
  const std::ptrdiff_t lo_delta = src.lo_delta;
  // Three rows get a base each, so they may lie in different groups (any
  // grouping); taller tiles take rows three at a time from one base.
  constexpr bool kPerRow = MR == 3;
  constexpr int kBases = kPerRow ? 3 : MR / 3;
  const uint8_t* row_base[kBases];
#pragma GCC unroll 8
  for (int b = 0; b < kBases; ++b) row_base[b] = src.at(src0 + (kPerRow ? b : 3 * b));
  typename Ops::Acc acc[D][MR][NR];
#pragma GCC unroll 2
  for (int d = 0; d < D; ++d)
#pragma GCC unroll 24
    for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
      for (int j = 0; j < NR; ++j) acc[d][r][j] = d == 0 && p.init ? Ops::load_acc(p.init + (nb0 + j) * 16) : Ops::zero();
  const int8_t* wg = w.data.data() + static_cast<std::size_t>(nb0) * p.w_stride;
  for (int t = 0; t < p.taps; ++t) {
    const int8_t* wb = wg + static_cast<std::size_t>(p.step[t]) * kBlockBytes;
    const uint8_t* q[kBases];
#pragma GCC unroll 8
    for (int b = 0; b < kBases; ++b) q[b] = row_base[b] + p.off[t];
    for (int kq = 0; kq < p.kq_tap; ++kq, wb += kBlockBytes) {
      typename Ops::W b[NR];
#pragma GCC unroll 4
      for (int j = 0; j < NR; ++j) b[j] = Ops::load_w(wb + static_cast<std::size_t>(j) * p.w_stride);
#pragma GCC unroll 24
      for (int r = 0; r < MR; ++r) {
        const uint8_t* ar = kPerRow ? q[r] : q[r / 3] + static_cast<std::size_t>(r % 3) * rs;
#pragma GCC unroll 2
        for (int d = 0; d < D; ++d)
#pragma GCC unroll 4
          for (int j = 0; j < NR; ++j) acc[d][r][j] = Ops::dot(acc[d][r][j], d == 0 ? ar : ar + lo_delta, b[j]);
      }
#pragma GCC unroll 8
      for (int b = 0; b < kBases; ++b) q[b] += kStep;
    }
  }
  // The rows' output and residual offsets (row_at's), from one division per tile and additions.
  RowsOut ro;
  {
    const int g = o.map.group, valid = o.map.valid;
    const std::size_t ld = o.map.ld, gs = o.map.group_stride, rld = o.res_map.ld, rgs = o.res_map.group_stride;
    int gi = g ? i0 / g : 0, gr = g ? i0 % g : i0;
    std::size_t oa = g ? gi * gs + gr * ld : gr * ld, ra = g ? gi * rgs + gr * rld : gr * rld;
    for (int r = 0; r < MR; ++r) {
      if (r < rows && (g == 0 || gr < valid)) {
        ro.out_at[ro.n] = oa;
        ro.res_at[ro.n] = ra;
        ro.row[ro.n++] = r;
      }
      if (g && ++gr == g) {
        gr = 0;
        ++gi;
        oa = gi * gs;
        ra = gi * rgs;
      } else {
        oa += ld;
        ra += rld;
      }
    }
  }
  // The epilogue runs row by row from the accumulators parked in memory:
  // unrolled over all MR rows it held every register and rebuilt its
  // constants per row (tile<2,12,1> spent two fifths of its time outside the
  // dot loop, the epilogue alone about a quarter).
#pragma GCC unroll 4
  for (int j = 0; j < NR; ++j) {
    const int c0 = (nb0 + j) * 16, cols = std::min(16, w.n - c0);
    if (cols <= 0) break;
    typename Ops::Acc hi[MR], lo[MR];
#pragma GCC unroll 24
    for (int r = 0; r < MR; ++r) {
      hi[r] = acc[0][r][j];
      if constexpr (D == 2) lo[r] = acc[1][r][j];
    }
    store_rows(hi, D == 2 ? lo : nullptr, ro, o, w, c0, cols);
  }
}

// All row tiles of one channel group of NR blocks, MR rows each.
template <int D, int MR, int NR>
void row_tiles(const GemmA& a, const PackedS8& w, const GemmOut& o, const Prep& p, int nb0) {
  const Rows src{a.data, a.row_stride, a.group, a.group_stride, D == 2 ? a.lo - a.data : 0};
  int i0 = 0;
  for (; i0 + MR <= a.m; i0 += MR) tile<D, MR, NR>(src, i0, w, o, p, i0, MR, nb0);
  if (i0 == a.m) return;
  const int rows = a.m - i0;
  if (a.taps > 1 || a.tap_first) {  // the caller keeps gemm_readable_rows(m) rows readable
    tile<D, MR, NR>(src, i0, w, o, p, i0, rows, nb0);
    return;
  }
  // The last rows through a zeroed copy (low digits after the high ones), so
  // nothing past row m is read.
  const std::size_t kb = static_cast<std::size_t>(w.k_pad);
  thread_local AlignedVector<uint8_t> scratch;
  scratch.assign(kb * MR * D, 0);
  for (int r = 0; r < rows; ++r) {
    std::memcpy(scratch.data() + r * kb, src.at(i0 + r), kb);
    if (D == 2) std::memcpy(scratch.data() + (MR + r) * kb, src.at(i0 + r) + src.lo_delta, kb);
  }
  const Rows copy{scratch.data(), kb, 0, 0, static_cast<std::ptrdiff_t>(MR * kb)};
  tile<D, MR, NR>(copy, 0, w, o, p, i0, rows, nb0);
}

// Taller tiles than three rows need groups of a multiple of three rows.
template <int D, int NR>
void group(const GemmA& a, const PackedS8& w, const GemmOut& o, const Prep& p, int nb0) {
  constexpr int MR = Ops::rows_for(NR, D);
  if constexpr (MR != 3) {
    if (a.group % 3 != 0) return row_tiles<D, 3, NR>(a, w, o, p, nb0);
  }
  row_tiles<D, MR, NR>(a, w, o, p, nb0);
}

// The channel groups of w's 16-channel blocks: balanced groups of at most
// kMaxBlocks blocks (96 channels: 3 + 3, not 4 + 2); f(first block, blocks).
template <class F>
void for_each_group(int blocks, F&& f) {
  const int groups = (blocks + Ops::kMaxBlocks - 1) / Ops::kMaxBlocks;
  int nb0 = 0;
  for (int g = 0; g < groups; ++g) {
    const int size = (blocks - nb0) / (groups - g);
    f(nb0, size);
    nb0 += size;
  }
}

// The tallest tile gemm() runs for n output channels of `digits` digits.
int tile_rows(int n, int digits) {
  int rows = 0;
  for_each_group((n + 15) / 16, [&](int, int size) { rows = std::max(rows, Ops::rows_for(size, digits)); });
  return rows;
}

template <int D>
void gemm_digits(const GemmA& a, const PackedS8& w, const GemmOut& o, const Prep& p) {
  for_each_group(w.n_pad / 16, [&](int nb0, int size) {
    switch (size) {
      case 1: group<D, 1>(a, w, o, p, nb0); break;
      case 2: if constexpr (Ops::kMaxBlocks >= 2) group<D, 2>(a, w, o, p, nb0); break;
      case 3: if constexpr (Ops::kMaxBlocks >= 3) group<D, 3>(a, w, o, p, nb0); break;
      default: if constexpr (Ops::kMaxBlocks >= 4) group<D, 4>(a, w, o, p, nb0); break;
    }
  });
}

void gemm(const GemmA& a, const PackedS8& w, const GemmOut& o) {
  if (a.m <= 0 || w.n <= 0) return;
  Prep p;
  p.taps = a.taps;
  p.kq_tap = (a.tap_first ? a.tap_k : a.taps > 1 ? w.k / a.taps : w.k_pad) / kStep;
  for (int t = 0; t < a.taps; ++t) {
    p.off[t] = a.tap_offset ? a.tap_offset[t] : 0;
    p.step[t] = a.tap_first ? a.tap_first[t] / kStep : t * p.kq_tap;
  }
  p.init = a.acc_init;
  p.w_stride = static_cast<std::size_t>(w.k_pad / kStep) * kBlockBytes;
  if (a.lo) gemm_digits<2>(a, w, o, p);
  else gemm_digits<1>(a, w, o, p);
}

}  // namespace
