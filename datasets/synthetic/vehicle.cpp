#include "datasets/synthetic/vehicle.h"

#include <algorithm>
#include <cmath>

namespace trajrobust::synth {

namespace {
constexpr double kTruckShare = 0.1;
constexpr double kMinGap = 0.1;         // m, keeps IDM finite when boxes touch
constexpr double kMinDistance = 0.5;    // m, for approach braking
}  // namespace

Vehicle draw_vehicle(AgentType type, bool allow_truck, Rng& rng) {
  Vehicle v;
  v.type = type;
  if (type == AgentType::kCyclist) {
    v.length = rng.uniform(1.6, 1.9);
    v.width = rng.uniform(0.6, 0.8);
    v.height = rng.uniform(1.6, 1.9);
    v.fixed_speed = rng.uniform(3.0, 7.0);
    v.headway = 1.0;
    v.max_accel = rng.uniform(0.8, 1.5);
    v.comfort_decel = 1.5;
    v.min_gap = 1.0;
  } else if (allow_truck && rng.bernoulli(kTruckShare)) {  // trucks and buses
    v.length = rng.uniform(7.0, 12.0);
    v.width = rng.uniform(2.4, 2.6);
    v.height = rng.uniform(3.0, 4.0);
    v.speed_factor = rng.uniform(0.8, 1.0);
    v.headway = rng.uniform(1.5, 2.2);
    v.max_accel = rng.uniform(0.8, 1.3);
    v.comfort_decel = rng.uniform(1.5, 2.2);
    v.min_gap = rng.uniform(2.0, 3.0);
    v.zone_factor = rng.uniform(0.75, 0.95);
  } else {
    v.length = rng.uniform(4.2, 5.0);
    v.width = rng.uniform(1.8, 2.0);
    v.height = rng.uniform(1.4, 1.8);
    v.speed_factor = rng.uniform(0.8, 1.15);
    v.headway = rng.uniform(1.0, 1.8);
    v.max_accel = rng.uniform(1.2, 2.5);
    v.comfort_decel = rng.uniform(2.0, 3.0);
    v.min_gap = rng.uniform(1.5, 2.5);
    v.zone_factor = rng.uniform(0.85, 1.15);
  }
  return v;
}

double idm_accel(const Vehicle& me, double v0, double gap, double dv) {
  const double r = me.v / v0;
  const double free = 1.0 - r * r * r * r;  // IDM's acceleration exponent of 4
  // Above the desired speed (a lower cap ahead) slow down no harder than comfortable.
  if (gap >= kNoGap) return std::max(me.max_accel * free, -me.comfort_decel);
  const double s_star =
      me.min_gap + std::max(0.0, me.v * me.headway + me.v * dv / (2 * std::sqrt(me.max_accel * me.comfort_decel)));
  const double ratio = s_star / std::max(gap, kMinGap);
  return me.max_accel * (free - ratio * ratio);
}

double approach_accel(const Vehicle& me, double v_target, double distance) {
  if (me.v <= v_target) return kNoGap;
  const double need = (me.v * me.v - v_target * v_target) / (2 * std::max(distance, kMinDistance));
  // need²/b: gentle while far, firmer than need once need passes b, so braking settles at b.
  return -std::min(need * need / me.comfort_decel, kMaxBrake);
}

}  // namespace trajrobust::synth
