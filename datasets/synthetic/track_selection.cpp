#include "datasets/synthetic/track_selection.h"

#include <algorithm>
#include <cmath>

namespace trajrobust::synth {

namespace {
constexpr int kMinHistoryValid = 3;              // of the 11 history steps, current included
constexpr int kMinFutureValid = kFutureSteps / 2;
constexpr double kScoreJitter = 8.0;             // m, keeps some straight, easy tracks
constexpr double kStationarySpeed = 0.5;
constexpr double kStationaryWeight = 0.3;
constexpr double kHardError = 3.0;               // m of CV error for difficulty 2
constexpr int kHardShareDivisor = 3;             // the hardest third
// Like WOMD's mined "interesting" agents, selection favours a path that leaves the
// straight line (turns, bends, lane changes, nudges) over a change of speed along it:
// the along-heading part of the error counts this much.
constexpr double kLongitudinalWeight = 0.4;
}  // namespace

CvError constant_velocity_error(const AgentTrack& track) {
  constexpr auto c = static_cast<size_t>(kCurrentStep);
  if (!track.valid[c]) return {};
  for (size_t t = kSteps - 1; t > c; --t) {
    if (!track.valid[t]) continue;
    const double dt = static_cast<double>(t - c) * kStepSeconds;
    const double ex = track.x[t] - (track.x[c] + track.vx[c] * dt), ey = track.y[t] - (track.y[c] + track.vy[c] * dt);
    const double hx = std::cos(track.heading[c]), hy = std::sin(track.heading[c]);
    return {std::hypot(ex, ey), std::abs(ex * hy - ey * hx), std::abs(ex * hx + ey * hy)};
  }
  return {};
}

void select_tracks_to_predict(std::vector<AgentTrack>& agents, const std::vector<uint8_t>& parked, Rng& rng,
                              const GeneratorConfig& config) {
  struct Candidate {
    size_t index;
    double error, score;
  };
  std::vector<Candidate> cands;
  int peds = 0, cyclists = 0;
  for (size_t i = 0; i < agents.size(); ++i) {
    const AgentTrack& a = agents[i];
    const double jitter = rng.uniform(0, kScoreJitter);  // drawn for every agent: stable streams
    if (parked[i] || !a.valid[kCurrentStep]) continue;
    int history = 0, future = 0;
    for (int t = 0; t < kSteps; ++t) (t <= kCurrentStep ? history : future) += a.valid[static_cast<size_t>(t)];
    if (history < kMinHistoryValid || future < kMinFutureValid) continue;
    const CvError cv = constant_velocity_error(a);
    const double error = cv.total;
    const double speed = std::hypot(a.vx[kCurrentStep], a.vy[kCurrentStep]);
    const double score =
        (cv.lateral + kLongitudinalWeight * cv.longitudinal + jitter) * (speed < kStationarySpeed ? kStationaryWeight : 1.0);
    cands.push_back({i, error, score});
    peds += a.type == AgentType::kPedestrian;
    cyclists += a.type == AgentType::kCyclist;
  }
  std::sort(cands.begin(), cands.end(), [](const Candidate& a, const Candidate& b) {
    return a.score != b.score ? a.score > b.score : a.index < b.index;
  });
  const int max_total = std::min(config.max_tracks_to_predict, kMaxTracksToPredict);
  const int ped_cap = std::min(peds, config.max_predicted_pedestrians);
  const int cyc_cap = std::min(cyclists, config.max_predicted_cyclists);
  const int vehicle_cap = std::max(0, max_total - ped_cap - cyc_cap);
  std::vector<Candidate> chosen;
  std::vector<uint8_t> taken(cands.size(), 0);
  int n_ped = 0, n_cyc = 0, n_veh = 0;
  for (size_t k = 0; k < cands.size() && static_cast<int>(chosen.size()) < max_total; ++k) {
    const AgentType type = agents[cands[k].index].type;
    int& n = type == AgentType::kPedestrian ? n_ped : type == AgentType::kCyclist ? n_cyc : n_veh;
    const int cap = type == AgentType::kPedestrian ? ped_cap : type == AgentType::kCyclist ? cyc_cap : vehicle_cap;
    if (n >= cap) continue;
    ++n;
    taken[k] = 1;
    chosen.push_back(cands[k]);
  }
  // Too few of some type: fill up with the best of the rest.
  for (size_t k = 0; k < cands.size() && static_cast<int>(chosen.size()) < max_total; ++k)
    if (!taken[k]) chosen.push_back(cands[k]);
  std::sort(chosen.begin(), chosen.end(), [](const Candidate& a, const Candidate& b) {
    return a.error != b.error ? a.error > b.error : a.index < b.index;
  });
  const size_t hard = (chosen.size() + kHardShareDivisor - 1) / kHardShareDivisor;
  for (size_t k = 0; k < chosen.size(); ++k) {
    AgentTrack& a = agents[chosen[k].index];
    a.predict = true;
    a.difficulty = k < hard && chosen[k].error > kHardError ? 2 : 1;
  }
}

}  // namespace trajrobust::synth
