// MotionCNN's input raster: the one definition of its geometry and channel
// layout, which every rasteriser (OpenCV now, Embree later) produces.
//
// 224 x 224 pixels, 25 channels, float in [0, 1], row-major [channel][row][col].
// The target sits at pixel (col 56, row 112) heading along +x (to the right),
// 0.76 m per pixel: 42.6 m behind it, 127.7 m ahead, 85.1 m to either side.
//   channels 0-2   the road as colour: each road type (lane, line and edge
//                  types, crosswalks, ...) has its own RGB colour; lanes
//                  controlled by a signal take the colour of its state at the
//                  current step instead.
//   channels 3-13  the target's box at history steps 0 ... 10 (10 = current)
//   channels 14-24 every other agent's box at history steps 0 ... 10
#pragma once

#include <array>
#include <cstdint>
#include <string_view>

#include "trajrobust/types.h"

namespace trajrobust {

// Which rasteriser draws it (rasterizer.h): embree (default), embree-rays, opencv, opencv-aa.
enum class RasterBackend { kEmbree, kEmbreeRays, kOpenCv, kOpenCvAA };
// Throws Error naming `what` for anything else.
RasterBackend parse_raster_backend(std::string_view text, std::string_view what = "--raster");
std::string_view raster_backend_name(RasterBackend backend);

}  // namespace trajrobust

namespace trajrobust::raster {

inline constexpr int kSize = 224;
inline constexpr int kChannels = 25;
inline constexpr int kRoadChannels = 3;
inline constexpr int kTargetChannel0 = 3;
inline constexpr int kOthersChannel0 = kTargetChannel0 + kHistorySteps;
inline constexpr float kMetresPerPixel = 0.76f;
inline constexpr float kTargetCol = 56.f, kTargetRow = 112.f;
// Road polylines are kRoadLineWidthPixels wide (0.95 m): with the one-pixel
// coverage ramp this gives the intensity profile of OpenCV's LINE_AA at
// thickness 1 (the reference's 1-pixel aliased lines carry 1 px of ink; LINE_AA
// about 1.3 px).
inline constexpr float kRoadLineWidthPixels = 1.25f;
inline constexpr std::size_t kPixels = static_cast<std::size_t>(kSize) * kSize;
inline constexpr std::size_t kFloats = kPixels * kChannels;
// Far enough that anything that can touch the raster is in the context.
inline constexpr float kContextRadius = 160.f;

// Agent frame (metres, x forward, y left) -> pixel centre coordinates (col, row).
inline float to_col(float x) { return kTargetCol + x / kMetresPerPixel; }
inline float to_row(float y) { return kTargetRow - y / kMetresPerPixel; }


using Rgb = std::array<float, 3>;

// Road colours, indexed by WOMD's tf.Example roadgraph type (0 ... 20).
inline constexpr int kRoadTypes = 21;
int roadgraph_type(MapKind kind, uint8_t subtype);
Rgb road_colour(int roadgraph_type);
// Where road features overlap, they are composited in increasing priority
// (lanes, driveways, crosswalks and speed bumps, road lines, road edges, stop
// signs), ties by feature order, so the result never depends on drawing order.
int road_priority(int roadgraph_type);
// A controlled lane's colour for a signal state (kUnknown: the lane's own colour).
bool signal_colour(SignalState state, Rgb& out);

}  // namespace trajrobust::raster
