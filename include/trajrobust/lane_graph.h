// The lane graph of one scene's map, inferred from the lane centrelines'
// geometry: lane B follows lane A when B starts where A ends. Shards keep no
// lane connectivity (the WOMD importer drops entry_lanes / exit_lanes, SUMO
// and the generator never wrote it), but every source joins its lanes end to
// start, so geometry recovers it for all of them alike. Definitions and
// tolerances: docs/datasets.md ("Behaviour statistics").
//
// Built from polylines in any frame (a shard scene's world frame, or a
// SceneContext's agent frame after a perturbation's map filters); only those
// whose kind is MapKind::kLane and that have at least two points count.
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <vector>

namespace trajrobust {

class LaneGraph {
 public:
  // Lane B follows lane A when B's first point is within kJoinDistance of A's
  // last point and B's first segment turns less than kJoinAngle from A's last.
  static constexpr float kJoinDistance = 1.0f;     // m
  static constexpr float kJoinAngle = 1.5707964f;  // rad, pi / 2

  // CSR polylines: feature f has points [offsets[f], offsets[f + 1]) of px, py.
  void build(std::span<const float> px, std::span<const float> py, std::span<const uint32_t> offsets,
             std::span<const uint8_t> kind);

  int num_lanes() const { return static_cast<int>(feature_.size()); }
  uint32_t feature(int lane) const { return feature_[static_cast<std::size_t>(lane)]; }  // index into the CSR given
  // The lane's points, as x() and y() index them (the graph keeps its own copy).
  uint32_t point_begin(int lane) const { return begin_[static_cast<std::size_t>(lane)]; }
  uint32_t point_end(int lane) const { return begin_[static_cast<std::size_t>(lane) + 1]; }
  std::span<const int> successors(int lane) const {
    const auto l = static_cast<std::size_t>(lane);
    return {succ_.data() + succ_begin_[l], succ_begin_[l + 1] - succ_begin_[l]};
  }
  int num_predecessors(int lane) const { return pred_count_[static_cast<std::size_t>(lane)]; }
  // A lane ending where two or more lanes begin: a fork, the entry of a junction.
  bool forks(int lane) const { return successors(lane).size() >= 2; }
  float x(uint32_t point) const { return px_[point]; }
  float y(uint32_t point) const { return py_[point]; }

  // The closest point of any lane centreline to (x, y).
  struct Nearest {
    int lane = -1;                 // -1: the map has no lane
    uint32_t segment = 0;          // the segment's first point, as x() and y() index it
    float t = 0;                   // along the segment, 0..1
    float distance = std::numeric_limits<float>::infinity();
    float lateral = 0;             // signed: positive left of the lane's direction
  };
  Nearest nearest(float x, float y) const;
  // The same among segments whose direction is within acos(min_cos) of the unit
  // vector (dir_x, dir_y): the lane a road user heading that way would be on.
  Nearest nearest_aligned(float x, float y, float dir_x, float dir_y, float min_cos) const;
  // The length of a lane's polyline, m (summed once, in build).
  float length(int lane) const { return length_[static_cast<std::size_t>(lane)]; }

 private:
  std::vector<uint32_t> feature_, begin_;  // begin_: lanes + 1 entries into a compacted point list
  std::vector<float> px_, py_;             // the lanes' points, compacted
  template <class Accept>
  Nearest nearest_where(float x, float y, Accept accept) const;

  std::vector<float> box_;                 // per lane: min x, min y, max x, max y
  std::vector<float> length_;              // per lane, m
  std::vector<uint32_t> succ_begin_;
  std::vector<int> succ_, pred_count_;
};

}  // namespace trajrobust
