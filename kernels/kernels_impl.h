// Internal to kernels/: the per-ISA tables the dispatcher chooses from.
#pragma once

#include "kernels/kernels.h"

namespace trajrobust::kernels {
namespace scalar { extern const KernelTable kTable; }
namespace avx2 { extern const KernelTable kTable; }
namespace avx512 { extern const KernelTable kTable; }
}  // namespace trajrobust::kernels
