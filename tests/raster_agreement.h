// Shared by the raster agreement tests: targets' frames turned by an angle,
// and per-channel IoU of half-lit pixels between two rasters.
#pragma once

#include <cmath>

#include "trajrobust/model_input.h"
#include "trajrobust/raster.h"

namespace trajrobust::testing {

// A pixel is on in a channel when it is at least half lit.
inline constexpr float kOnThreshold = 0.5f;

inline ModelInput rotated(const ModelInput& in, float angle) {
  ModelInput r = in;
  const float c = std::cos(angle), s = std::sin(angle);
  for (std::size_t i = 0; i < r.frame.size(); ++i) {
    auto& f = r.frame[i];
    const float nc = f.cos_h * c - f.sin_h * s, ns = f.sin_h * c + f.cos_h * s;
    f.cos_h = nc;
    f.sin_h = ns;
    r.frame_heading[i] += angle;
  }
  return r;
}

struct Iou {
  double inter = 0, uni = 0;
  void add(bool a, bool b) {
    inter += a && b;
    uni += a || b;
  }
  // Adds one channel of two rasters.
  void add_channel(const float* a, const float* b, int channel) {
    const std::size_t o = static_cast<std::size_t>(channel) * raster::kPixels;
    for (std::size_t p = 0; p < raster::kPixels; ++p) add(a[o + p] >= kOnThreshold, b[o + p] >= kOnThreshold);
  }
  double value() const { return uni > 0 ? inter / uni : 1.0; }
};

}  // namespace trajrobust::testing
