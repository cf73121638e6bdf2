// Internal to kernels/: the per-ISA tables the dispatcher chooses from.
#pragma once

#include "kernels/kernels.h"

namespace trajrobust::kernels {
namespace scalar { extern const KernelTable kTable; }
namespace avx2 { extern const KernelTable kTable; }
namespace avx512 { extern const KernelTable kTable; }
// The int8 GEMM per ISA (kernels/gemm_s8.cpp).
void gemm_u8s8_scalar(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc);
void gemm_u8s8_avx2(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc);
void gemm_u8s8_avx512(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc);
void gemm_u8s8_avx512vnni(const uint8_t* a, std::size_t lda, int m, const PackedS8& w, int32_t* c, std::size_t ldc);
}  // namespace trajrobust::kernels
