// The int8 peak probe: 24 independent register-resident vpdpbusd chains, so
// neither latency nor memory binds; what bench/bench_int8.cpp divides by.
// Written in assembly: with intrinsics GCC either spills 24 accumulators or,
// with an optimisation barrier per instruction (the first version), halves the
// issue rate; both under-reported the peak by 25-60%.
#include "kernels/kernels.h"

namespace trajrobust::kernels {

__attribute__((target("avx512f,avx512bw,avx512vnni"))) uint64_t int8_peak_probe(uint64_t rounds, int32_t* sink) {
  constexpr int kChains = 24;
  if (rounds == 0) return 0;
  uint64_t n = rounds;
  int32_t out = 0;
  __asm__ volatile(
      "vpternlogd $0xff, %%zmm30, %%zmm30, %%zmm30\n\t"
      "vpabsb %%zmm30, %%zmm31\n\t"  // all 1 bytes: u8 x s8 = 1
      ".irp r,0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23\n\t"
      "vpxord %%zmm\\r, %%zmm\\r, %%zmm\\r\n\t"
      ".endr\n\t"
      "1:\n\t"
      ".irp r,0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23\n\t"
      "vpdpbusd %%zmm31, %%zmm31, %%zmm\\r\n\t"
      ".endr\n\t"
      "dec %0\n\t"
      "jnz 1b\n\t"
      ".irp r,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21,22,23\n\t"
      "vpaddd %%zmm\\r, %%zmm0, %%zmm0\n\t"
      ".endr\n\t"
      "vmovd %%xmm0, %1\n\t"
      "vzeroupper\n\t"
      : "+r"(n), "=r"(out)
      :
      : "cc", "memory", "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9", "xmm10", "xmm11",
        "xmm12", "xmm13", "xmm14", "xmm15", "xmm16", "xmm17", "xmm18", "xmm19", "xmm20", "xmm21", "xmm22", "xmm23", "xmm30",
        "xmm31");
  *sink = out;
  return rounds * kChains * 64;  // MACs: 16 lanes x 4 products per vpdpbusd
}

// The same for AVX2 machines: the sequence gemm_u8s8's AVX2 kernel runs,
// vpmaddubsw (32 u8 x s8 products into 16 pairs) then vpmaddwd by ones and
// vpaddd into int32; 6 independent chains fill the 16 ymm registers.
__attribute__((target("avx2"))) uint64_t int8_peak_probe_avx2(uint64_t rounds, int32_t* sink) {
  constexpr int kChains = 6;
  if (rounds == 0) return 0;
  uint64_t n = rounds;
  int32_t out = 0;
  __asm__ volatile(
      "vpcmpeqd %%ymm15, %%ymm15, %%ymm15\n\t"
      "vpabsb %%ymm15, %%ymm14\n\t"  // all 1 bytes: u8 x s8 = 1
      "vpabsw %%ymm15, %%ymm15\n\t"  // all 1 words
      ".irp r,0,1,2,3,4,5\n\t"
      "vpxor %%ymm\\r, %%ymm\\r, %%ymm\\r\n\t"
      ".endr\n\t"
      "1:\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm6\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm7\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm8\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm9\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm10\n\t"
      "vpmaddubsw %%ymm14, %%ymm14, %%ymm11\n\t"
      "vpmaddwd %%ymm15, %%ymm6, %%ymm6\n\t"
      "vpmaddwd %%ymm15, %%ymm7, %%ymm7\n\t"
      "vpmaddwd %%ymm15, %%ymm8, %%ymm8\n\t"
      "vpmaddwd %%ymm15, %%ymm9, %%ymm9\n\t"
      "vpmaddwd %%ymm15, %%ymm10, %%ymm10\n\t"
      "vpmaddwd %%ymm15, %%ymm11, %%ymm11\n\t"
      "vpaddd %%ymm6, %%ymm0, %%ymm0\n\t"
      "vpaddd %%ymm7, %%ymm1, %%ymm1\n\t"
      "vpaddd %%ymm8, %%ymm2, %%ymm2\n\t"
      "vpaddd %%ymm9, %%ymm3, %%ymm3\n\t"
      "vpaddd %%ymm10, %%ymm4, %%ymm4\n\t"
      "vpaddd %%ymm11, %%ymm5, %%ymm5\n\t"
      "dec %0\n\t"
      "jnz 1b\n\t"
      "vpaddd %%ymm1, %%ymm0, %%ymm0\n\t"
      "vpaddd %%ymm2, %%ymm0, %%ymm0\n\t"
      "vpaddd %%ymm3, %%ymm0, %%ymm0\n\t"
      "vpaddd %%ymm4, %%ymm0, %%ymm0\n\t"
      "vpaddd %%ymm5, %%ymm0, %%ymm0\n\t"
      "vmovd %%xmm0, %1\n\t"
      "vzeroupper\n\t"
      : "+r"(n), "=r"(out)
      :
      : "cc", "memory", "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9", "xmm10", "xmm11",
        "xmm14", "xmm15");
  *sink = out;
  return rounds * kChains * 32;  // MACs: 32 products per vpmaddubsw
}

Int8Probe best_int8_probe() {
  if (isa_supported(Isa::kAvx512Vnni)) return {"vpdpbusd", int8_peak_probe};
  if (isa_supported(Isa::kAvx2)) return {"vpmaddubsw+vpmaddwd", int8_peak_probe_avx2};
  return {"", nullptr};
}

}  // namespace trajrobust::kernels
