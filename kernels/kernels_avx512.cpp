// The AVX-512 (F, BW, DQ, VL) instantiation of kernels_generic.inc.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <immintrin.h>

#include "kernels/kernels_impl.h"
#include "kernels/target.h"
#include "kernels/rng_spec.h"

// GCC 12 warns about the intrinsics headers' own undefined-vector idiom.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
TRAJROBUST_TARGET_PUSH("avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")
#include "kernels/vec_avx512.h"

namespace trajrobust::kernels::avx512 {
#define THIS_ISA Isa::kAvx512
#define GEMM_U8S8 gemm_u8s8_avx512
#include "kernels/kernels_generic.inc"
#undef GEMM_U8S8
#undef THIS_ISA
}  // namespace trajrobust::kernels::avx512
TRAJROBUST_TARGET_POP()
