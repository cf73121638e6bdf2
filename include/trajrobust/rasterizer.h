// Drawing MotionCNN's raster (layout: raster.h) for one target.
#pragma once

#include "trajrobust/raster.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {

enum class LineStyle {
  kAliased,      // 1-pixel LINE_8, as the reference MotionCNN draws
  kAntiAliased,  // LINE_AA
};

// OpenCV reference rasteriser: cv::polylines for road features, cv::fillConvexPoly
// for agent boxes. `ctx` must have been built for (in, slot) with a radius of at
// least raster::kContextRadius. Writes raster::kFloats values to `out`.
void rasterize_opencv(const ModelInput& in, int slot, const SceneContext& ctx, float* out,
                      LineStyle style = LineStyle::kAliased);

}  // namespace trajrobust
