// The AVX2 + FMA instantiation of kernels_generic.inc.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <immintrin.h>

#include "kernels/kernels_impl.h"
#include "kernels/target.h"
#include "kernels/rng_spec.h"

TRAJROBUST_TARGET_PUSH("avx2,fma")
#include "kernels/vec_avx2.h"

namespace trajrobust::kernels::avx2 {
#define THIS_ISA Isa::kAvx2
#define GEMM_U8S8 gemm_u8s8_avx2
#include "kernels/kernels_generic.inc"
#undef GEMM_U8S8
#undef THIS_ISA
}  // namespace trajrobust::kernels::avx2
TRAJROBUST_TARGET_POP()
