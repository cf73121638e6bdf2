#include "kernels/kernels.h"

#include <algorithm>
#include <cmath>

#include "kernels/kernels_impl.h"
#include "trajrobust/error.h"

namespace trajrobust::kernels {

const KernelTable& kernels_for(Isa isa) {
  if (!isa_supported(isa)) throw Error("ISA " + std::string(isa_name(isa)) + ": not supported by this CPU");
  switch (isa) {
    case Isa::kScalar: return scalar::kTable;
    case Isa::kAvx2: return avx2::kTable;
    case Isa::kAvx512: return avx512::kTable;
    case Isa::kAvx512Vnni: {
      // The AVX-512 table with the VNNI int8 GEMM; the float kernels are the same.
      static const KernelTable vnni = [] {
        KernelTable t = avx512::kTable;
        t.isa = Isa::kAvx512Vnni;
        t.gemm_u8s8 = gemm_u8s8_avx512vnni;
        return t;
      }();
      return vnni;
    }
  }
  return scalar::kTable;
}

PixelRect box_pixel_rect(const BoxPx& b, int size) {
  // Half extents of the box's bounding rectangle, plus the one-pixel coverage ramp.
  const float ex = std::fabs(b.ux) * b.half_length + std::fabs(b.uy) * b.half_width + 1.f;
  const float ey = std::fabs(b.uy) * b.half_length + std::fabs(b.ux) * b.half_width + 1.f;
  PixelRect r;
  if (!(std::isfinite(b.cx) && std::isfinite(b.cy) && std::isfinite(ex) && std::isfinite(ey))) return r;
  const auto lo = [](float v) { return static_cast<int>(std::clamp(std::floor(v), -1.f, 1e6f)); };
  const auto hi = [size](float v) { return static_cast<int>(std::clamp(std::ceil(v), -1.f, static_cast<float>(size - 1))) + 1; };
  r.c0 = std::max(lo(b.cx - ex), 0);
  r.c1 = std::min(hi(b.cx + ex), size);
  r.r0 = std::max(lo(b.cy - ey), 0);
  r.r1 = std::min(hi(b.cy + ey), size);
  if (r.empty()) return PixelRect{};
  return r;
}

const KernelTable& kernels() { return kernels_for(active_isa()); }

}  // namespace trajrobust::kernels
