// Drawing MotionCNN's raster (layout: raster.h) for one target, and the road
// geometry index the raster and MultiPath++'s segment query share.
//
// The rasterisers all produce the same layout:
//   embree      (default) the scene's road polylines live in one Embree BVH,
//               built once per scene in world coordinates and reused for every
//               target and every perturbation of that scene; per 16 x 16 tile
//               of the target's raster one point query finds the segments that
//               reach it (empty tiles are skipped) and a SIMD kernel evaluates
//               their coverage. Agent boxes come from the vectorised scan
//               converter (kernels::draw_box). Every shape follows
//               kernels::edge_coverage: anti-aliased, exact width,
//               rotation-invariant.
//   embree-rays the same index, the raster as orthographic rays in 16-wide
//               packets with an intersection filter (slower: see
//               docs/benchmarks.md);
//   opencv      the reference: cv::polylines / cv::fillConvexPoly, 1-pixel
//               aliased lines as the reference MotionCNN draws them;
//   opencv-aa   the same with LINE_AA.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <span>
#include <unordered_map>
#include <string_view>
#include <vector>

#include "trajrobust/aligned.h"
#include "trajrobust/raster.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {

// One scene's road segments in an Embree BVH, world coordinates relative to
// origin(). A segment is a chord over a run of consecutive points of one
// polyline, every point of which lies within 0.02 px of it (straight stretches
// become one segment); a one-point feature is a zero-length segment, drawn as
// a dot; closed features (crosswalks, speed bumps, driveways) also get their
// closing segment. Points that are non-finite or absurdly far are left out
// (and counted): the polyline breaks there.
// Map points the road index (and so the raster and MultiPath++) uses: finite
// and within kFarMetres of the world origin (WOMD's coordinates stay well within).
inline constexpr float kFarMetres = 1e7f;
inline bool usable_map_point(float x, float y) {
  return std::isfinite(x) && std::isfinite(y) && std::fabs(x) < kFarMetres && std::fabs(y) < kFarMetres;
}

// Where a raster drew into a canvas. bounds[c] is channel c's bounding
// rectangle: the channel is zero outside it. `rects` are rectangles whose
// union holds every pixel drawn (each also inside its channel's bounds):
// much tighter where a channel's shapes are scattered, as the other agents'
// boxes of one time step are across the whole raster (on the generated
// scenes their bounds are about 7,500 pixels a channel, their boxes a few
// dozen each). Clearing and quantising go by `rects`; the stem and the
// training patches, which work by whole rows and patches, by `bounds`.
struct RasterInk {
  struct Rect {
    int channel;
    kernels::PixelRect r;
  };
  std::array<kernels::PixelRect, raster::kChannels> bounds{};
  std::vector<Rect> rects;
  void add(int channel, const kernels::PixelRect& r);  // empty rectangles add nothing
  void clear() {
    bounds.fill({});
    rects.clear();
  }
};

class RoadScene {
 public:
  RoadScene(const Shard& shard, uint32_t scene);
  ~RoadScene();
  RoadScene(const RoadScene&) = delete;
  RoadScene& operator=(const RoadScene&) = delete;

  struct Segment {
    float x0, y0, x1, y1;   // relative to origin()
    uint32_t feature;       // index within the scene's features
    uint32_t point, point_end;  // shard point rows of the chord's ends: it covers pairs [point, point_end)
    uint32_t key;           // drawing order: priority << 24 | feature
    bool closing;           // the closing edge of a closed feature (not a point pair)
  };
  int num_segments() const { return static_cast<int>(segments_.size()); }
  int num_features() const { return num_features_; }
  const Segment& segment(uint32_t id) const { return segments_[id]; }
  float origin_x() const { return ox_; }
  float origin_y() const { return oy_; }
  uint64_t skipped_points() const { return skipped_points_; }  // non-finite or far, left out
  uint64_t degenerate_segments() const { return degenerate_; }  // zero length (stop signs, repeated points): dots

  // Road channels 0-2 of the raster for the agent frame `frame` (world -> agent).
  // `keep[feature]` (scene-local) says whether a feature survives map_dropout;
  // null keeps every feature. Writes 3 * raster::kPixels floats.
  // One BVH point query finds the segments that can reach the raster; they
  // are binned into the 16 x 16 tiles they reach (a tile nothing reaches is
  // skipped) and kernels::tile_segment evaluates their coverage, 16 pixels
  // per vector.
  // With `ink`, `out` must already be zero: only the tiles something reaches
  // are written, and each row's runs of them join `ink` (channels 0-2).
  void draw(const kernels::Frame& frame, const uint8_t* keep, float* out, RasterInk* ink = nullptr) const;
  // The same raster from orthographic rays (16-wide packets over 4 x 4 pixels,
  // empty packets skipped by a point query per tile) with an intersection
  // filter computing coverage per hit: `--raster embree-rays`, kept for the
  // benchmark; equal to draw() up to float rounding.
  void draw_rays(const kernels::Frame& frame, const uint8_t* keep, float* out) const;
  // Ids of every segment whose distance to world point (x, y) may be <= radius
  // (a superset from the BVH's bounds; the caller applies its exact test).
  void query(float x, float y, float radius, std::vector<uint32_t>& ids) const;

  struct Impl;

 private:
  std::vector<Segment> segments_;
  std::vector<raster::Rgb> colour_;  // per feature, with the current signal state applied
  int num_features_ = 0;
  float ox_ = 0, oy_ = 0;
  uint64_t skipped_points_ = 0, degenerate_ = 0;
  std::unique_ptr<Impl> impl_;
};

// The most recently used road indices, each built once on its first use: a
// batch's targets and every perturbation of them share one build. Safe to
// share between threads (a scene asked for during its build waits for it);
// lookup and eviction are O(1). Whoever wants indices to outlive the default
// per-thread cache owns one and points ModelInput::roads at it (training keeps
// every scene of its run). An index stays valid while its shared_ptr is held,
// evicted or not. A build that throws leaves its error cached for that scene.
class RoadSceneCache {
 public:
  explicit RoadSceneCache(std::size_t capacity);
  ~RoadSceneCache();
  RoadSceneCache(const RoadSceneCache&) = delete;
  RoadSceneCache& operator=(const RoadSceneCache&) = delete;

  std::shared_ptr<const RoadScene> get(const std::shared_ptr<const Shard>& shard, uint32_t scene);
  std::size_t capacity() const { return capacity_; }
  std::size_t size() const;
  uint64_t builds() const;  // indices built so far (misses)

 private:
  struct Key {
    const Shard* shard;
    uint32_t scene;
    bool operator==(const Key&) const = default;
  };
  struct KeyHash {
    std::size_t operator()(const Key& k) const;
  };
  struct Entry;
  const std::size_t capacity_;
  mutable std::mutex mu_;
  std::list<Key> use_;  // most recently used first
  std::unordered_map<Key, Entry, KeyHash> entries_;
  uint64_t builds_ = 0;
};
// Each thread's default cache: a sweep reads scenes in order, and a batch
// spans about 64 / 8 scenes; a few more keep the next batch's first scene.
inline constexpr std::size_t kDefaultRoadSceneCache = 12;
// Training's bound (a generated scene's index is a few hundred kB).
inline constexpr std::size_t kMaxTrainingRoadScenes = 8192;
// The road index of a target's scene from this thread's default cache.
std::shared_ptr<const RoadScene> road_scene(const AgentBatch& batch, int slot);
// The same from the input's own cache (ModelInput::roads), or the thread's default one.
std::shared_ptr<const RoadScene> road_scene(const ModelInput& in, int slot);
// Scene-local feature keep mask for the target's perturbation (map_dropout);
// false when the whole map is removed (missing_road).
bool map_keep_mask(const ModelInput& in, int slot, const RoadScene& road, std::vector<uint8_t>& keep);

// The whole 25-channel raster of one target with the chosen rasteriser.
// `ctx` is scratch (rebuilt here). Writes raster::kFloats values to `out`.
void rasterize(const ModelInput& in, int slot, RasterBackend backend, SceneContext& ctx, float* out);

// The Embree path with a given road index (rasterize() takes it from the cache).
// With `ink` (empty, as draw_boxes'), `out` must already be zero.
void rasterize_embree(const ModelInput& in, int slot, const RoadScene& road, SceneContext& ctx, float* out, bool rays = false,
                      RasterInk* ink = nullptr);

// A box the scan converter draws into one channel.
struct ChannelBox {
  int channel;
  kernels::BoxPx box;
};

// What the Embree rasterisers draw for one target under one input, layer by
// layer: the road (channels 0-2), the target's boxes (3-13) and the other
// agents' boxes (14-24). The layers' channels are disjoint, and each layer's
// pixels are a function of its part of the plan alone, so a canvas that
// already holds a layer as planned keeps it.
struct RasterPlan {
  bool rays = false;                        // the road by draw_rays (embree-rays)
  std::shared_ptr<const RoadScene> road;    // null: no road (missing_road)
  kernels::Frame frame;                     // the road's agent frame
  std::vector<uint8_t> keep;                // map_dropout's per-feature mask; empty: every feature
  std::vector<ChannelBox> target, others;   // in drawing order
};
// The plan of `in`'s target `slot` (ctx is scratch: the target's other
// agents). With `others`, the other agents' boxes are that plan's (the caller
// knows they are the same) and ctx is not built.
void plan_raster(const ModelInput& in, int slot, bool rays, SceneContext& ctx, RasterPlan& plan, const RasterPlan* others = nullptr);

// A raster kept from one target to the next, so that most of its 5 MB is
// neither cleared nor read again: a raster covers a few boxes and the road's
// tiles, and the rest is zero. `ink` says where the last raster drew; the
// next rasterize() clears only its rectangles, and MotionCNN quantises only
// those (docs/architecture.md). Each layer remembers what it holds, so the
// next raster redraws only the layers its plan changes: the study's late
// detection keeps the original's road and other agents, missing road its
// boxes.
struct RasterCanvas {
  AlignedVector<float> data;  // raster::kFloats once drawn into
  RasterInk ink;              // the layers' rectangles, road first (a fresh raster's order)
  static constexpr int kLayers = 3;
  struct Layer {
    bool held = false;  // the layer's pixels are those `key` describes
    RasterInk ink;      // where the layer drew (its channels only)
    // Unique over every canvas and redraw (0: never drawn): the same version,
    // the same pixels, so a reader (MotionCNN's u8 planes) can keep its copy.
    uint64_t version = 0;
  };
  std::array<Layer, kLayers> layers;
  // The road layer's key; the road held weakly (a live index at this address is the same one).
  struct RoadKey {
    bool rays = false;
    const RoadScene* road = nullptr;
    std::weak_ptr<const RoadScene> alive;
    kernels::Frame frame;
    std::vector<uint8_t> keep;
  } road_key;
  std::vector<ChannelBox> target_key, others_key;
  // No layer held, and no ink: a fresh canvas, or one a backend that draws
  // everything (OpenCV) is about to fill.
  void forget() {
    for (Layer& l : layers) {
      l.held = false;
      l.ink.clear();
    }
    ink.clear();
  }
};
// The layer each channel belongs to (0 road, 1 target, 2 other agents).
inline int raster_layer(int channel) {
  return channel < raster::kRoadChannels ? 0 : (channel < raster::kOthersChannel0 ? 1 : 2);
}
// Draws `plan` into the canvas: the layers it holds otherwise are cleared (by
// their rectangles) and redrawn, the rest kept. The pixels and the ink's
// bounds are those of a fresh raster.
void draw_plan(const RasterPlan& plan, RasterCanvas& canvas);
// A rough cost of draw_plan(plan, canvas): what it would redraw, weighted (the
// road far above the boxes), for ordering several inputs' rasters.
int redraw_cost(const RasterPlan& plan, const RasterCanvas& canvas);
// One target's rasters under several inputs (a batch's perturbations), one
// after another in `canvas`, in the order that redraws least: greedily the
// input of least redraw_cost next, ties to the earlier. visit(k) is called
// while the canvas holds input k's raster (the same bytes as rasterize()).
// Inputs where the target is unobserved are skipped. The OpenCV backends draw
// each raster whole, in input order.
void rasterize_each(std::span<const ModelInput* const> inputs, int slot, RasterBackend backend, SceneContext& ctx,
                    RasterCanvas& canvas, const std::function<void(std::size_t)>& visit);
// The element offset of rectangle `r`'s first pixel in channel `channel` of
// the [channel][row][col] layout; its rows are raster::kSize apart.
inline std::size_t rect_offset(const kernels::PixelRect& r, int channel) {
  return static_cast<std::size_t>(channel) * raster::kPixels + static_cast<std::size_t>(r.r0) * raster::kSize + static_cast<std::size_t>(r.c0);
}
// A whole channel as a rectangle (the ink of a backend that draws every pixel).
inline constexpr kernels::PixelRect kWholeChannel{0, raster::kSize, 0, raster::kSize};
// rasterize() into the canvas: the same floats in canvas.data. The embree
// backend reports tight rectangles (embree-rays: its road channels whole);
// the OpenCV ones mark every channel whole.
void rasterize(const ModelInput& in, int slot, RasterBackend backend, SceneContext& ctx, RasterCanvas& canvas);
// The canvas's raster channels-last, [224][224][25] (each pixel's channels side
// by side, the layout libtorch's oneDNN convolutions train fastest on), by the
// interleave kernel: the canvas holds the whole raster, zeros included.
void to_channels_last(const RasterCanvas& canvas, float* out);
// The canvas's raster as a patchify convolution's sparse input (k x k
// patches, kernels::PatchBlock): each channel's bounding rectangle widened to
// whole patches (the canvas is zero outside it, so the patches are exact), its
// patches into `out` (room for raster::kFloats: a channel's patches are at
// most its plane) and blocks[0 .. kChannels) (offsets into `out`). Returns
// the floats written. MotionCNN training's stem reads only these (kernels::patch_conv).
std::size_t to_patches(const RasterCanvas& canvas, int k, float* out, kernels::PatchBlock* blocks);
// `r` grown to cover `add` (empty rectangles add nothing).
void grow(kernels::PixelRect& r, const kernels::PixelRect& add);

// The two halves, for tests and benchmarks.
// Boxes (channels 3-24) by the scan converter; ctx must hold the target's other agents.
// With `ink`, the box channels must already be zero and each box drawn joins `ink`.
void draw_boxes(const ModelInput& in, int slot, const SceneContext& ctx, float* out, RasterInk* ink = nullptr);
// OpenCV reference; ctx must have been built for (in, slot) with the map and a
// radius of at least raster::kContextRadius.
void rasterize_opencv(const ModelInput& in, int slot, const SceneContext& ctx, float* out, bool anti_aliased);

}  // namespace trajrobust
