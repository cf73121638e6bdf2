// Pedestrians on the sidewalks: they walk along them, turn corners onto the
// next arm and cross at crosswalks, waiting for their signal (or a gap in
// traffic where there is none). A few stand still.
#pragma once

#include <vector>

#include "datasets/synthetic/generator.h"
#include "datasets/synthetic/road_network.h"
#include "datasets/synthetic/rng.h"
#include "datasets/synthetic/truth_track.h"

namespace trajrobust::synth {

// A pedestrian on a crosswalk, seen by vehicles that must yield.
struct CrosswalkUser {
  double offset = 0;     // lateral position on the crosswalk's arm
  double direction = 0;  // +1 moving towards larger offsets, -1 towards smaller
};

class PedestrianSim {
 public:
  // Creates the pedestrians and their truth tracks.
  PedestrianSim(const RoadNetwork& net, Rng& rng, const GeneratorConfig& config, std::vector<TruthTrack>& truth);

  // busy[c] is set when a vehicle is about to pass crosswalk c.
  void step(double t, const std::vector<uint8_t>& busy);
  void record(int step, double t, std::vector<TruthTrack>& truth) const;
  const std::vector<std::vector<CrosswalkUser>>& crosswalk_users() const { return users_; }

 private:
  struct WaitPoint {
    double s = 0, s_end = 0;             // path stretch on the crosswalk
    double from = 0, to = 0;             // lateral offsets at its ends
    int crosswalk = -1;
  };
  struct Pedestrian {
    Polyline path;
    std::vector<WaitPoint> waits;
    size_t next_wait = 0;
    bool cleared = false, standing = false, active = true;
    double s = 0, v = 0, v_desired = 0, heading = 0;
    double lateral = 0, sway_amplitude = 0, sway_rate = 0, sway_phase = 0;
    int truth = -1;
  };
  class PathBuilder;

  Pedestrian make_pedestrian();
  bool may_cross(const Pedestrian& ped, const WaitPoint& w, double t, const std::vector<uint8_t>& busy) const;

  const RoadNetwork& net_;
  Rng& rng_;
  std::vector<Pedestrian> peds_;
  std::vector<std::vector<CrosswalkUser>> users_;
};

}  // namespace trajrobust::synth
