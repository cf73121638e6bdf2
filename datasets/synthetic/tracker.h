// What a perception stack would report for the simulated agents: correlated
// position, heading and velocity noise, occlusion gaps, a detection range
// around the SDC, and WOMD's zeroed fields where a track is not valid.
#pragma once

#include <cstdint>
#include <vector>

#include "datasets/synthetic/generator.h"
#include "datasets/synthetic/rng.h"
#include "datasets/synthetic/truth_track.h"
#include "trajrobust/scene.h"

namespace trajrobust::synth {

struct Observation {
  std::vector<AgentTrack> agents;  // only agents valid at least once, in shuffled order
  std::vector<uint8_t> parked;     // per agent
  int sdc_index = -1;
};

// truth is in the world frame; sdc indexes it.
Observation observe_tracks(const std::vector<TruthTrack>& truth, int sdc, Rng& rng, const GeneratorConfig& config);

}  // namespace trajrobust::synth
