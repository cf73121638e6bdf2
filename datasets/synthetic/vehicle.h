// One road user that drives on lanes (a car, truck, bus or cyclist): its box,
// driver parameters, simulation state, and the Intelligent Driver Model.
#pragma once

#include <cstdint>
#include <vector>

#include "datasets/synthetic/rng.h"
#include "trajrobust/types.h"

namespace trajrobust::synth {

inline constexpr double kNoGap = 1e9;     // gap meaning "no leader"
inline constexpr double kMaxBrake = 7.0;  // m/s², physical braking limit

// Progress through an all-way stop.
enum class StopPhase : uint8_t { kApproach, kWaiting, kCleared };

struct Vehicle {
  AgentType type = AgentType::kVehicle;
  double length = 4.5, width = 1.9, height = 1.6;
  int truth = -1;
  std::vector<int> route;  // lane ids: incoming lane, connector, outgoing lane
  size_t leg = 0;
  double s = 0, v = 0, accel = 0;
  double speed_factor = 1, fixed_speed = 0;  // desired = limit × factor, or fixed (cyclists)
  double headway = 1.4, max_accel = 1.5, comfort_decel = 2, min_gap = 2, zone_factor = 1;
  // For a stop line or a yield ahead the driver holds speed until stopping there takes
  // this deceleration, then brakes at a steady rate to stand at it (IDM alone would
  // start braking softly ten seconds out, which a history shows).
  double stop_onset = 1.5;
  double lat = 0, lat_dot = 0, lat_target = 0;  // offset from the lane centre, left positive
  // Drift within the lane on top of lat (drivers do not hold the centreline): eased moves
  // from one offset to the next, around a bias of the driver's own.
  double wander = 0, wander_dot = 0, wander_bias = 0;
  double wander_from = 0, wander_to = 0, wander_elapsed = 0, wander_duration = 0, wander_wait = 0;
  int lc_from = -1;
  double lc_elapsed = 0, lc_duration = 0, lc_start_lat = 0, next_lc_check = 0;
  bool yellow_go = false, active = true;
  StopPhase stop_phase = StopPhase::kApproach;
  double stop_since = 0, stop_wait = 0;
  int lane() const { return route[leg]; }
};

// A box and driver: a car, a truck or bus (about one in ten, when allowed), or a cyclist.
Vehicle draw_vehicle(AgentType type, bool allow_truck, Rng& rng);

// IDM acceleration towards desired speed v0 behind a leader `gap` metres
// ahead (kNoGap: none) that is `dv` slower.
double idm_accel(const Vehicle& me, double v0, double gap, double dv);

// Braking towards a lower speed v_target `distance` metres ahead: late and
// firm like a driver, settling on the comfortable deceleration.
double approach_accel(const Vehicle& me, double v_target, double distance);

}  // namespace trajrobust::synth
