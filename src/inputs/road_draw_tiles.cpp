// RoadScene::draw (the default `--raster embree`): one BVH point query finds
// the segments that can reach the raster, they are binned into the 16 x 16
// tiles they reach, and kernels::tile_segment and tile_composite draw each
// tile's features bottom-up in drawing order.
#include <bit>
#include <cmath>
#include <cstring>
#include <tuple>

#include "src/inputs/road_index_internal.h"

namespace trajrobust {

namespace {

using road::kHalfWidthPx;
using road::kMpp;
using Segment = RoadScene::Segment;

// Marks every kept segment the raster's disc can reach.
struct MarkQuery {
  const Segment* segs;
  const uint8_t* keep;
  uint8_t* mark;
};

bool mark_query(RTCPointQueryFunctionArguments* a) {
  auto* q = static_cast<MarkQuery*>(a->userPtr);
  if (!q->keep || q->keep[q->segs[a->primID].feature]) q->mark[a->primID] = 1;
  return false;
}

// A candidate in raster pixel coordinates, with the rows it can light (road::segment_rows).
struct PixelSegment {
  float c0, r0, c1, r1;
  uint32_t key;
  int row0, row1;
};

}  // namespace

void RoadScene::draw(const kernels::Frame& f, const uint8_t* keep, float* out, RasterInk* ink) const {
  if (!ink) std::memset(out, 0, raster::kRoadChannels * raster::kPixels * sizeof(float));
  if (!impl_->scene) return;
  const auto& k = kernels::kernels();
  constexpr int T = kernels::kTile, kTiles = raster::kSize / T;
  static_assert(kTiles <= 32, "a row of tiles is one 32-bit mask (kernels::tile_reach)");
  constexpr float kReachPx = kHalfWidthPx + 0.5f;
  constexpr float kTileReachPx = T * 0.70710678f + kReachPx + 1.f / 64.f;  // tile half-diagonal + line reach
  constexpr float kCentre = 0.5f * (raster::kSize - 1);
  constexpr float kDiscM = (kCentre * 1.41421356f + kReachPx + 1.f) * kMpp;  // the raster's circumscribed disc + reach

  // 1. One BVH point query: the segments that can reach the raster's disc.
  thread_local std::vector<uint8_t> mark;
  mark.assign(segments_.size(), 0);
  {
    const float ax = (kCentre - raster::kTargetCol) * kMpp, ay = (raster::kTargetRow - kCentre) * kMpp;
    alignas(16) RTCPointQuery q;
    q.x = f.x0 - ox_ + f.cos_h * ax - f.sin_h * ay;
    q.y = f.y0 - oy_ + f.sin_h * ax + f.cos_h * ay;
    q.z = 0.f;
    q.time = 0.f;
    q.radius = kDiscM;
    RTCPointQueryContext pq_ctx;
    rtcInitPointQueryContext(&pq_ctx);
    MarkQuery mq{segments_.data(), keep, mark.data()};
    rtcPointQuery(impl_->scene, &q, &pq_ctx, mark_query, &mq);
  }

  // 2. Into pixel coordinates, binned into the 16 x 16 tiles each one reaches.
  //    Walking segments in id order keeps every tile's list in drawing order.
  thread_local std::vector<PixelSegment> cand;
  thread_local std::vector<uint32_t> bins[kTiles * kTiles];
  cand.clear();
  for (auto& b : bins) b.clear();
  const float bx = ox_ - f.x0, by = oy_ - f.y0, cs = f.cos_h / kMpp, sn = f.sin_h / kMpp;
  for (std::size_t id = 0; id < segments_.size(); ++id) {
    if (!mark[id]) continue;
    const Segment& s = segments_[id];
    const float dx0 = s.x0 + bx, dy0 = s.y0 + by, dx1 = s.x1 + bx, dy1 = s.y1 + by;
    PixelSegment p{raster::kTargetCol + (cs * dx0 + sn * dy0), raster::kTargetRow - (cs * dy0 - sn * dx0),
                   raster::kTargetCol + (cs * dx1 + sn * dy1), raster::kTargetRow - (cs * dy1 - sn * dx1), s.key, 0, 0};
    std::tie(p.row0, p.row1) = road::segment_rows(std::min(p.r0, p.r1), std::max(p.r0, p.r1));
    const int tx0 = std::max(0, kernels::floor_int((std::min(p.c0, p.c1) - kReachPx) / T));
    const int tx1 = std::min(kTiles - 1, kernels::floor_int((std::max(p.c0, p.c1) + kReachPx) / T));
    const int ty0 = std::max(0, kernels::floor_int((std::min(p.r0, p.r1) - kReachPx) / T));
    const int ty1 = std::min(kTiles - 1, kernels::floor_int((std::max(p.r0, p.r1) + kReachPx) / T));
    if (tx0 > tx1 || ty0 > ty1) continue;  // off the raster
    const auto index = static_cast<uint32_t>(cand.size());
    cand.push_back(p);
    if (tx0 == tx1 && ty0 == ty1) {
      bins[ty0 * kTiles + tx0].push_back(index);
      continue;
    }
    // A long segment's bounding box covers tiles it never reaches: a tile
    // gets it if its centre is within kTileReachPx (kernels::tile_reach: a
    // row of tiles at a time, in one vector).
    uint32_t reached[kTiles];
    k.tile_reach(p.c0, p.r0, p.c1, p.r1, kTileReachPx * kTileReachPx, tx0, tx1, ty0, ty1, reached);
    for (int ty = ty0; ty <= ty1; ++ty)
      for (uint32_t m = reached[ty - ty0]; m != 0; m &= m - 1) bins[ty * kTiles + std::countr_zero(m)].push_back(index);
  }

  // 3. Per tile: features bottom-up in drawing order, composited straight
  //    into the raster (zero there: cleared above, or by the canvas); within
  //    one feature, each pixel keeps its largest coverage. Tiles nothing
  //    reaches stay zero.
  alignas(64) float cov[T * T];
  std::fill(cov, cov + T * T, 0.f);
  for (int ty = 0; ty < kTiles; ++ty) {
    int run = -1;  // the first tile of this row's current run of drawn tiles
    const auto end_run = [&](int tx) {
      if (ink && run >= 0)
        for (int c = 0; c < raster::kRoadChannels; ++c) ink->add(c, kernels::PixelRect{run * T, tx * T, ty * T, ty * T + T});
      run = -1;
    };
    for (int tx = 0; tx < kTiles; ++tx) {
      const std::vector<uint32_t>& bin = bins[ty * kTiles + tx];
      if (bin.empty()) {
        end_run(tx);
        continue;
      }
      if (run < 0) run = tx;
      float* tile = out + static_cast<std::size_t>(ty * T) * raster::kSize + static_cast<std::size_t>(tx * T);
      const float ox = static_cast<float>(tx * T), oy = static_cast<float>(ty * T);
      for (std::size_t i = 0; i < bin.size();) {
        const uint32_t key = cand[bin[i]].key;
        int rows0 = T, rows1 = 0;  // the rows this feature touches
        for (; i < bin.size() && cand[bin[i]].key == key; ++i) {
          const PixelSegment& p = cand[bin[i]];
          const int row0 = std::max(0, p.row0 - ty * T), row1 = std::min(T, p.row1 - ty * T);
          if (row0 >= row1) continue;
          k.tile_segment(cov, row0, row1, p.c0 - ox, p.r0 - oy, p.c1 - ox, p.r1 - oy, kHalfWidthPx);
          rows0 = std::min(rows0, row0);
          rows1 = std::max(rows1, row1);
        }
        if (rows0 >= rows1) continue;
        k.tile_composite(tile, raster::kPixels, raster::kSize, cov, colour_[key & 0xFFFFFFu].data(), rows0, rows1);
        k.zero_rows(cov + rows0 * T, T, rows1 - rows0, T);  // whole-row vector stores, as tile_segment reads them
      }
    }
    end_run(kTiles);
  }
}

}  // namespace trajrobust
