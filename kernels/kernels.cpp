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
  // Coverage is zero half a pixel and more outside the box (edge_coverage),
  // so a lit pixel's centre lies strictly within the box's bounding rectangle
  // grown by half a pixel; 1/64 px more is far above the kernels' rounding
  // (Kernels.BoxPixelRectHoldsEveryLitPixel).
  constexpr float kRamp = 0.5f + 1.f / 64.f;
  const float ex = std::fabs(b.ux) * b.half_length + std::fabs(b.uy) * b.half_width + kRamp;
  const float ey = std::fabs(b.uy) * b.half_length + std::fabs(b.ux) * b.half_width + kRamp;
  PixelRect r;
  if (!(std::isfinite(b.cx) && std::isfinite(b.cy) && std::isfinite(ex) && std::isfinite(ey))) return r;
  // Off the channel (most of a scene's other agents): what the clamps below give.
  const auto fsize = static_cast<float>(size);
  if (b.cx + ex <= 0.f || b.cx - ex >= fsize || b.cy + ey <= 0.f || b.cy - ey >= fsize) return r;
  // The pixels c with lo < c < hi. Clamping before rounding gives the same
  // ints as after, and keeps them in range.
  const auto first = [fsize](float lo) { return floor_int(std::clamp(lo, -1.f, fsize)) + 1; };
  const auto end = [fsize](float hi) { return ceil_int(std::clamp(hi, -1.f, fsize)); };
  r.c0 = std::max(first(b.cx - ex), 0);
  r.c1 = std::min(end(b.cx + ex), size);
  r.r0 = std::max(first(b.cy - ey), 0);
  r.r1 = std::min(end(b.cy + ey), size);
  if (r.empty()) return PixelRect{};
  return r;
}

const KernelTable& kernels() { return kernels_for(active_isa()); }

}  // namespace trajrobust::kernels
