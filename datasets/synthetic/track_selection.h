// Chooses WOMD-style tracks_to_predict: agents seen now, with history and
// most of their future, favouring non-trivial motion and type diversity.
#pragma once

#include <cstdint>
#include <vector>

#include "datasets/synthetic/generator.h"
#include "datasets/synthetic/rng.h"
#include "trajrobust/scene.h"

namespace trajrobust::synth {

// Displacement error of a constant-velocity extrapolation from the current
// step at the last valid future step (total < 0 if it cannot be computed), and
// its parts across and along the current heading.
struct CvError {
  double total = -1, lateral = 0, longitudinal = 0;
};
CvError constant_velocity_error(const AgentTrack& track);

// Sets predict and difficulty on at most config.max_tracks_to_predict agents.
void select_tracks_to_predict(std::vector<AgentTrack>& agents, const std::vector<uint8_t>& parked, Rng& rng,
                              const GeneratorConfig& config);

}  // namespace trajrobust::synth
