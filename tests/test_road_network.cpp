// The generator's roads and drivers where the map has to matter: arms that bend
// somewhere along their length (not from the junction at one constant
// curvature), curve speed caps over the bend only, and drivers who drift within
// their lane instead of riding its centreline.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "datasets/synthetic/generator.h"
#include "datasets/synthetic/rng.h"
#include "datasets/synthetic/road_network.h"
#include "trajrobust/lane_graph.h"

namespace trajrobust {
namespace {

using synth::Arm;
using synth::Bend;
using synth::RoadNetwork;

std::vector<RoadNetwork> networks(int n) {
  std::vector<RoadNetwork> v;
  for (int i = 0; i < n; ++i) {
    synth::Rng rng(static_cast<uint64_t>(1000 + i));
    v.push_back(synth::build_road_network(rng, synth::GeneratorConfig{}));
  }
  return v;
}

TEST(RoadNetwork, ArmFrameIsContinuousThroughItsBends) {
  int bent = 0, s_curves = 0;
  for (const RoadNetwork& net : networks(60))
    for (const Arm& arm : net.arms) {
      bent += arm.bends[0].length > 0;
      s_curves += arm.bends[1].length > 0;
      double heading_change = 0;
      for (double s = -5; s < arm.length; s += 0.25) {
        const synth::Pose2 a = arm.frame(s), b = arm.frame(s + 0.25);
        // A step of 0.25 m of arc moves 0.25 m (a chord a hair shorter on a bend) and turns smoothly.
        const double step = std::hypot(b.p.x - a.p.x, b.p.y - a.p.y);
        ASSERT_NEAR(step, 0.25, 1e-3) << "s " << s;
        const double turn = std::remainder(std::atan2(b.t.y, b.t.x) - std::atan2(a.t.y, a.t.x), 2 * synth::kPi);
        ASSERT_LE(std::abs(turn), 0.25 / 39.9) << "tighter than the smallest radius at s " << s;
        heading_change += turn;
      }
      EXPECT_NEAR(heading_change, arm.total_turn(), 1e-6);
      for (const Bend& b : arm.bends) {
        if (b.length > 0) {
          EXPECT_LE(b.s_begin + b.length, arm.length + 1e-9);
        }
      }
    }
  EXPECT_GT(bent, 40) << "arms with a bend";
  EXPECT_GT(s_curves, 5) << "arms with an S-curve";
}

TEST(RoadNetwork, CurveCapsCoverTheBendNotTheLane) {
  int local = 0;
  for (const RoadNetwork& net : networks(60))
    for (const synth::Lane& lane : net.lanes) {
      if (lane.role == synth::LaneRole::kConnector) continue;
      const std::vector<double> k = lane.path.curvatures();
      for (const synth::SpeedZone& z : lane.zones) {
        if (z.v_max <= 3.5 + 1e-9) continue;  // a speed bump
        // Every point of the lane under a curve cap is on the bend or within the merge gap of it,
        // and the cap is what the sharpest point of the stretch allows.
        double sharpest = 0;
        for (size_t i = 0; i < k.size(); ++i)
          if (lane.path.s_at_vertex(i) >= z.s_begin && lane.path.s_at_vertex(i) <= z.s_end) sharpest = std::max(sharpest, k[i]);
        EXPECT_NEAR(z.v_max, std::sqrt(2.5 / sharpest), 1e-9);
        local += z.s_begin > 5 || z.s_end < lane.path.length() - 5;
      }
    }
  EXPECT_GT(local, 20) << "caps over part of a lane";
}

// Vehicle tracks on the original map: the distance from the nearest lane
// centreline that runs their way, at the current step of moving vehicles.
TEST(GeneratorStatistics, VehiclesDriftWithinTheirLane) {
  std::vector<double> offset;
  for (int i = 0; i < 40; ++i) {
    const Scene s = synth::generate_scene(77, static_cast<uint64_t>(i));
    std::vector<float> px, py;
    std::vector<uint32_t> off{0};
    std::vector<uint8_t> kind;
    for (const MapFeature& f : s.map) {
      for (const MapPoint& p : f.points) {
        px.push_back(static_cast<float>(p.x));
        py.push_back(static_cast<float>(p.y));
      }
      off.push_back(static_cast<uint32_t>(px.size()));
      kind.push_back(static_cast<uint8_t>(f.kind));
    }
    LaneGraph g;
    g.build(px, py, off, kind);
    for (const AgentTrack& a : s.agents) {
      constexpr auto c = static_cast<size_t>(kCurrentStep);
      if (a.type != AgentType::kVehicle || !a.valid[c] || std::hypot(a.vx[c], a.vy[c]) < 5) continue;
      const float speed = std::hypot(a.vx[c], a.vy[c]);
      const auto n = g.nearest_aligned(a.x[c], a.y[c], a.vx[c] / speed, a.vy[c] / speed, 0.9f);
      if (n.lane >= 0) offset.push_back(n.distance);
    }
  }
  ASSERT_GT(offset.size(), 300u);
  std::sort(offset.begin(), offset.end());
  const double p50 = offset[offset.size() / 2], p95 = offset[offset.size() * 95 / 100];
  EXPECT_GT(p50, 0.1) << "drivers hold the centreline to the tracker's noise";
  EXPECT_LT(p50, 0.5);
  EXPECT_LT(p95, 1.2) << "drift leaves the lane";
}

}  // namespace
}  // namespace trajrobust
