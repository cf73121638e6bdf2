// Lane connectivity from geometry (include/trajrobust/lane_graph.h).
#include "trajrobust/lane_graph.h"

#include <algorithm>
#include <cmath>

#include "trajrobust/types.h"

namespace trajrobust {

void LaneGraph::build(std::span<const float> px, std::span<const float> py, std::span<const uint32_t> offsets,
                      std::span<const uint8_t> kind) {
  feature_.clear();
  begin_.assign(1, 0);
  px_.clear();
  py_.clear();
  box_.clear();
  length_.clear();
  for (std::size_t f = 0; f < kind.size(); ++f) {
    const uint32_t b = offsets[f], e = offsets[f + 1];
    if (kind[f] != static_cast<uint8_t>(MapKind::kLane) || e - b < 2) continue;
    feature_.push_back(static_cast<uint32_t>(f));
    float lo_x = px[b], lo_y = py[b], hi_x = px[b], hi_y = py[b];
    float len = 0;
    for (uint32_t p = b; p < e; ++p) {
      if (p > b) len += std::hypot(px[p] - px[p - 1], py[p] - py[p - 1]);
      px_.push_back(px[p]);
      py_.push_back(py[p]);
      lo_x = std::min(lo_x, px[p]);
      lo_y = std::min(lo_y, py[p]);
      hi_x = std::max(hi_x, px[p]);
      hi_y = std::max(hi_y, py[p]);
    }
    begin_.push_back(static_cast<uint32_t>(px_.size()));
    box_.insert(box_.end(), {lo_x, lo_y, hi_x, hi_y});
    length_.push_back(len);
  }

  // Successors: lanes sorted by their first point's x, so each lane's end
  // looks only at starts within kJoinDistance in x.
  const int n = num_lanes();
  std::vector<int> by_start(static_cast<std::size_t>(n));
  for (int l = 0; l < n; ++l) by_start[static_cast<std::size_t>(l)] = l;
  const auto start_x = [&](int l) { return px_[point_begin(l)]; };
  std::sort(by_start.begin(), by_start.end(), [&](int a, int b) { return start_x(a) < start_x(b) || (start_x(a) == start_x(b) && a < b); });
  succ_begin_.assign(1, 0);
  succ_.clear();
  pred_count_.assign(static_cast<std::size_t>(n), 0);
  constexpr float kJoin2 = kJoinDistance * kJoinDistance;
  const float min_cos = std::cos(kJoinAngle);
  for (int a = 0; a < n; ++a) {
    const uint32_t last = point_end(a) - 1;
    const float ex = px_[last], ey = py_[last];
    const float dx0 = ex - px_[last - 1], dy0 = ey - py_[last - 1];
    const auto from = std::lower_bound(by_start.begin(), by_start.end(), ex - kJoinDistance,
                                       [&](int l, float v) { return start_x(l) < v; });
    const std::size_t first_succ = succ_.size();
    for (auto it = from; it != by_start.end() && start_x(*it) <= ex + kJoinDistance; ++it) {
      const int b = *it;
      if (b == a) continue;
      const uint32_t s = point_begin(b);
      const float ddx = px_[s] - ex, ddy = py_[s] - ey;
      if (ddx * ddx + ddy * ddy > kJoin2) continue;
      const float dx1 = px_[s + 1] - px_[s], dy1 = py_[s + 1] - py_[s];
      const float norm = std::sqrt((dx0 * dx0 + dy0 * dy0) * (dx1 * dx1 + dy1 * dy1));
      if (norm <= 0 || (dx0 * dx1 + dy0 * dy1) < min_cos * norm) continue;
      succ_.push_back(b);
      ++pred_count_[static_cast<std::size_t>(b)];
    }
    std::sort(succ_.begin() + static_cast<std::ptrdiff_t>(first_succ), succ_.end());  // lane order, whatever the sort's ties
    succ_begin_.push_back(static_cast<uint32_t>(succ_.size()));
  }
}

template <class Accept>
LaneGraph::Nearest LaneGraph::nearest_where(float x, float y, Accept accept) const {
  Nearest best;
  float best2 = std::numeric_limits<float>::infinity();
  for (int l = 0; l < num_lanes(); ++l) {
    const float* box = &box_[static_cast<std::size_t>(l) * 4];
    const float bx = std::max({box[0] - x, 0.f, x - box[2]}), by = std::max({box[1] - y, 0.f, y - box[3]});
    if (bx * bx + by * by >= best2) continue;  // no point of this lane can be closer
    for (uint32_t p = point_begin(l); p + 1 < point_end(l); ++p) {
      const float sx = px_[p + 1] - px_[p], sy = py_[p + 1] - py_[p];
      const float len2 = sx * sx + sy * sy;
      if (!accept(sx, sy, len2)) continue;
      const float rx = x - px_[p], ry = y - py_[p];
      const float t = len2 > 0 ? std::clamp((rx * sx + ry * sy) / len2, 0.f, 1.f) : 0.f;
      const float qx = rx - t * sx, qy = ry - t * sy;
      const float d2 = qx * qx + qy * qy;
      if (d2 < best2) {
        best2 = d2;
        best.lane = l;
        best.segment = p;
        best.t = t;
        const float cross = sx * ry - sy * rx;  // > 0: left of the segment's direction
        best.distance = std::sqrt(d2);
        best.lateral = cross >= 0 ? best.distance : -best.distance;
      }
    }
  }
  return best;
}

LaneGraph::Nearest LaneGraph::nearest(float x, float y) const {
  return nearest_where(x, y, [](float, float, float) { return true; });
}

LaneGraph::Nearest LaneGraph::nearest_aligned(float x, float y, float dir_x, float dir_y, float min_cos) const {
  return nearest_where(x, y, [&](float sx, float sy, float len2) {
    const float dot = sx * dir_x + sy * dir_y;
    return len2 > 0 && dot > 0 && dot * dot >= min_cos * min_cos * len2;
  });
}

}  // namespace trajrobust
