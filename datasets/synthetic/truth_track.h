// Ground-truth motion of one simulated agent over the recorded steps, in the
// scene's local frame until the generator places it in the world.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

#include "datasets/synthetic/geometry.h"
#include "trajrobust/types.h"

namespace trajrobust::synth {

struct TruthTrack {
  AgentType type = AgentType::kVehicle;
  double length = 0, width = 0, height = 0;
  bool parked = false;
  std::array<double, kSteps> x{}, y{}, z{}, heading{}, vx{}, vy{};
  std::array<uint8_t, kSteps> alive{};

  void set(int step, Vec2 p, double yaw, Vec2 v) {
    const auto i = static_cast<size_t>(step);
    x[i] = p.x;
    y[i] = p.y;
    heading[i] = wrap_angle(yaw);
    vx[i] = v.x;
    vy[i] = v.y;
    alive[i] = 1;
  }
};

}  // namespace trajrobust::synth
