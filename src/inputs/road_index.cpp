// The road index (RoadScene, rasterizer.h): one scene's road polylines as
// chords in an Embree BVH of quads, each quad covering every point within the
// line's coverage support of its segment. Built once per scene in world
// coordinates, relative to the scene's first usable point.
#include <tbb/task_arena.h>

#include <cmath>

#include "src/inputs/road_index_internal.h"
#include "trajrobust/error.h"

namespace trajrobust {

namespace {

using road::kMpp;
using road::kReachM;
using road::within_chord;
using Segment = RoadScene::Segment;

}  // namespace

RoadScene::RoadScene(const Shard& sh, uint32_t scene_index) : impl_(std::make_unique<Impl>()) {
  const SceneView view = sh.scene(scene_index);
  const auto kind = sh.column<uint8_t>(shard::kFeatureKind);
  const auto subtype = sh.column<uint8_t>(shard::kFeatureSubtype);
  const auto pt_off = sh.column<uint32_t>(shard::kFeaturePointOffsets);
  const float* gx = sh.column<float>(shard::kPointX).data();
  const float* gy = sh.column<float>(shard::kPointY).data();
  num_features_ = static_cast<int>(view.feature_end - view.feature_begin);
  colour_.resize(static_cast<std::size_t>(num_features_));

  // Origin: the scene's first usable point, so float geometry keeps its precision.
  for (uint32_t p = pt_off[view.feature_begin]; p < pt_off[view.feature_end]; ++p)
    if (usable_map_point(gx[p], gy[p])) {
      ox_ = gx[p];
      oy_ = gy[p];
      break;
    }
  const auto usable = [&](uint32_t p) { return usable_map_point(gx[p], gy[p]); };
  for (uint32_t ft = view.feature_begin; ft < view.feature_end; ++ft) {
    const uint32_t f = ft - view.feature_begin;
    const auto k = static_cast<MapKind>(kind[ft]);
    const int type = raster::roadgraph_type(k, subtype[ft]);
    raster::Rgb colour = raster::road_colour(type), lit;
    if (raster::signal_colour(current_signal(view, ft), lit)) colour = lit;
    colour_[f] = colour;
    const uint32_t key = static_cast<uint32_t>(raster::road_priority(type)) << 24 | f;
    const uint32_t p0 = pt_off[ft], p1 = pt_off[ft + 1];
    for (uint32_t p = p0; p < p1; ++p) skipped_points_ += usable(p) ? 0 : 1;
    const auto add = [&](uint32_t a, uint32_t b, bool closing) {
      Segment s{gx[a] - ox_, gy[a] - oy_, gx[b] - ox_, gy[b] - oy_, f, a, b, key, closing};
      if (s.x0 == s.x1 && s.y0 == s.y1) ++degenerate_;
      segments_.push_back(s);
    };
    if (p1 - p0 == 1) {
      if (usable(p0)) add(p0, p0, false);  // a stop sign: a dot
      continue;
    }
    // Runs of usable points; each run becomes as few segments as keep every
    // point within kMergeTolerance of the drawn chord.
    for (uint32_t p = p0; p + 1 < p1;) {
      if (!usable(p) || !usable(p + 1)) {
        ++p;
        continue;
      }
      uint32_t end = p + 1;
      road::ChordSleeve sleeve(gx, gy, p);
      while (end + 1 < p1 && usable(end + 1)) {
        sleeve.add(end);  // the interior of the chord p .. end + 1
        if (!sleeve.certainly_within(end + 1) && !within_chord(gx, gy, p, end + 1)) break;
        ++end;
      }
      add(p, end, false);
      p = end;
    }
    const bool closed = k == MapKind::kCrosswalk || k == MapKind::kSpeedBump || k == MapKind::kDriveway;
    if (closed && p1 - p0 > 2 && usable(p1 - 1) && usable(p0)) add(p1 - 1, p0, true);
  }
  if (segments_.empty()) return;
  // In drawing order, so a tile's candidates sorted by id are sorted by key.
  std::stable_sort(segments_.begin(), segments_.end(), [](const Segment& a, const Segment& b) { return a.key < b.key; });

  RTCDevice dev = embree_device();
  impl_->scene = rtcNewScene(dev);
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_QUAD);
  const std::size_t n = segments_.size();
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), 4 * n));
  auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4, 4 * sizeof(unsigned), n));
  if (!v || !idx) throw Error("Embree: cannot allocate road geometry: " + embree_error(dev));
  for (std::size_t i = 0; i < n; ++i) {
    const Segment& s = segments_[i];
    float tx = s.x1 - s.x0, ty = s.y1 - s.y0;
    const float len = std::hypot(tx, ty);
    if (len > 0.f) {
      tx /= len;
      ty /= len;
    } else {
      tx = 1.f;
      ty = 0.f;
    }
    // The segment's reach rectangle: extended by kReachM along and across it.
    const float ax = s.x0 - tx * kReachM, ay = s.y0 - ty * kReachM, bx = s.x1 + tx * kReachM, by = s.y1 + ty * kReachM;
    const float nx = -ty * kReachM, ny = tx * kReachM;
    const float corners[4][2] = {{ax + nx, ay + ny}, {bx + nx, by + ny}, {bx - nx, by - ny}, {ax - nx, ay - ny}};
    for (int c = 0; c < 4; ++c) {
      v[(4 * i + c) * 3 + 0] = corners[c][0];
      v[(4 * i + c) * 3 + 1] = corners[c][1];
      v[(4 * i + c) * 3 + 2] = 0.f;
      idx[4 * i + c] = static_cast<unsigned>(4 * i + c);
    }
  }
  rtcSetGeometryIntersectFilterFunction(g, road::ray_coverage_filter);
  rtcCommitGeometry(g);
  rtcAttachGeometry(impl_->scene, g);
  rtcReleaseGeometry(g);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_MEDIUM);
#if defined(__SANITIZE_THREAD__)
  // The TSan build only (docs/reliability.md): Embree builds its BVH on TBB through
  // TBB code compiled into the uninstrumented libembree3, whose hand-offs TSan
  // cannot see, so there one thread builds it. The road raster does not depend on
  // how the BVH was built (Raster.SameBytesWhateverTheOrderAndThreads).
  tbb::task_arena(1).execute([&] { rtcCommitScene(impl_->scene); });
#else
  rtcCommitScene(impl_->scene);
#endif
  if (rtcGetDeviceError(dev) != RTC_ERROR_NONE) throw Error("Embree: cannot build the road scene of " + std::string(view.scenario_id()));
}

RoadScene::~RoadScene() = default;

}  // namespace trajrobust
