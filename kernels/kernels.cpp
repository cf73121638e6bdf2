#include "kernels/kernels.h"

#include "kernels/kernels_impl.h"
#include "trajrobust/error.h"

namespace trajrobust::kernels {

const KernelTable& kernels_for(Isa isa) {
  if (!isa_supported(isa)) throw Error("ISA " + std::string(isa_name(isa)) + ": not supported by this CPU");
  switch (isa) {
    case Isa::kScalar: return scalar::kTable;
    case Isa::kAvx2: return avx2::kTable;
    // The float kernels have no VNNI-specific version; the int8 ones will.
    case Isa::kAvx512:
    case Isa::kAvx512Vnni: return avx512::kTable;
  }
  return scalar::kTable;
}

const KernelTable& kernels() { return kernels_for(active_isa()); }

}  // namespace trajrobust::kernels
