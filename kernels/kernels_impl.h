// Internal to kernels/: the per-ISA tables the dispatcher chooses from.
#pragma once

#include "kernels/kernels.h"

namespace trajrobust::kernels {
namespace scalar { extern const KernelTable kTable; }
namespace avx2 { extern const KernelTable kTable; }
namespace avx512 { extern const KernelTable kTable; }
// The int8 GEMM per ISA (kernels/gemm_s8.cpp).
void gemm_u8s8_scalar(const GemmA& a, const PackedS8& w, const GemmOut& out);
void gemm_u8s8_avx2(const GemmA& a, const PackedS8& w, const GemmOut& out);
void gemm_u8s8_avx512(const GemmA& a, const PackedS8& w, const GemmOut& out);
void gemm_u8s8_avx512vnni(const GemmA& a, const PackedS8& w, const GemmOut& out);
}  // namespace trajrobust::kernels
