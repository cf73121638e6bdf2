// What the AVX-512 versions of gemm_u8s8 share (VNNI and BW differ only in
// the dot product and their tile heights); included into each one's namespace.
struct Avx512Ops {
  using Acc = __m512i;
  using W = __m512i;
  static constexpr int kMaxBlocks = 4;
  static Acc zero() { return _mm512_setzero_si512(); }
  static Acc load_acc(const int32_t* p) { return _mm512_loadu_si512(p); }
  static W load_w(const int8_t* p) { return _mm512_load_si512(p); }
  // Four activation bytes in every 32-bit lane.
  static __m512i broadcast4(const uint8_t* a4) {
    int32_t v;
    std::memcpy(&v, a4, 4);
    return _mm512_set1_epi32(v);
  }
};
