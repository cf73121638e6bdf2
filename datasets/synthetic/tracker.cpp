#include "datasets/synthetic/tracker.h"

#include <algorithm>
#include <cmath>

namespace trajrobust::synth {

namespace {
constexpr double kPositionCorrelation = 0.85;  // per step, AR(1)
constexpr double kHeadingCorrelation = 0.7;
constexpr double kVelocityCorrelation = 0.6;
constexpr double kHeightNoise = 0.02;
constexpr double kSecondGapProbability = 0.3;
constexpr int kMinIdBase = 100, kMaxIdBase = 3000, kMaxIdStep = 60;

// Correlated measurement noise: an AR(1) process with stationary deviation sd.
class ArNoise {
 public:
  ArNoise(double sd, double rho) : sd_(sd), rho_(rho), innovation_(sd * std::sqrt(1 - rho * rho)) {}
  double next(Rng& rng) {
    value_ = started_ ? rho_ * value_ + innovation_ * rng.normal() : sd_ * rng.normal();
    started_ = true;
    return value_;
  }

 private:
  double sd_, rho_, innovation_, value_ = 0;
  bool started_ = false;
};
}  // namespace

Observation observe_tracks(const std::vector<TruthTrack>& truth, int sdc, Rng& rng, const GeneratorConfig& config) {
  Observation obs;
  const double range = rng.uniform(config.min_detection_range_m, config.max_detection_range_m);
  const TruthTrack& ego = truth[static_cast<size_t>(sdc)];
  int next_id = rng.uniform_int(kMinIdBase, kMaxIdBase);
  for (size_t i = 0; i < truth.size(); ++i) {
    const TruthTrack& tr = truth[i];
    const bool is_sdc = static_cast<int>(i) == sdc;
    std::array<uint8_t, kSteps> valid{};
    for (size_t t = 0; t < kSteps; ++t) {
      const double d = std::hypot(tr.x[t] - ego.x[t], tr.y[t] - ego.y[t]);
      valid[t] = tr.alive[t] && (is_sdc || d <= range) ? 1 : 0;
    }
    if (!is_sdc && rng.bernoulli(config.occlusion_probability)) {
      const int gaps = rng.bernoulli(kSecondGapProbability) ? 2 : 1;
      for (int g = 0; g < gaps; ++g) {
        const int len = rng.uniform_int(1, std::max(1, config.max_occlusion_steps));
        const int start = rng.uniform_int(0, kSteps - len);
        std::fill(valid.begin() + start, valid.begin() + start + len, uint8_t{0});
      }
    }
    double pos_sd = config.vehicle_position_noise_m, yaw_sd = config.vehicle_heading_noise_deg;
    if (tr.type == AgentType::kPedestrian) {
      pos_sd = config.pedestrian_position_noise_m;
      yaw_sd = config.pedestrian_heading_noise_deg;
    } else if (tr.type == AgentType::kCyclist) {
      pos_sd = config.cyclist_position_noise_m;
      yaw_sd = config.cyclist_heading_noise_deg;
    }
    ArNoise nx(pos_sd, kPositionCorrelation), ny(pos_sd, kPositionCorrelation);
    ArNoise nh(yaw_sd * kDegree, kHeadingCorrelation);
    ArNoise nvx(config.velocity_noise_mps, kVelocityCorrelation), nvy(config.velocity_noise_mps, kVelocityCorrelation);
    AgentTrack out;
    out.type = tr.type;
    out.length = static_cast<float>(tr.length);
    out.width = static_cast<float>(tr.width);
    out.height = static_cast<float>(tr.height);
    bool any = false;
    for (size_t t = 0; t < kSteps; ++t) {
      // Noise is drawn at every step so that it stays correlated across gaps.
      const double ex = nx.next(rng), ey = ny.next(rng), eh = nh.next(rng);
      const double evx = nvx.next(rng), evy = nvy.next(rng), ez = kHeightNoise * rng.normal();
      if (!valid[t]) continue;
      any = true;
      out.valid[t] = 1;
      out.x[t] = static_cast<float>(tr.x[t] + ex);
      out.y[t] = static_cast<float>(tr.y[t] + ey);
      out.z[t] = static_cast<float>(tr.z[t] + ez);
      out.heading[t] = static_cast<float>(wrap_angle(tr.heading[t] + eh));
      out.vx[t] = static_cast<float>(tr.vx[t] + evx);
      out.vy[t] = static_cast<float>(tr.vy[t] + evy);
    }
    if (!any) continue;
    out.id = next_id;
    next_id += rng.uniform_int(1, kMaxIdStep);
    if (is_sdc) obs.sdc_index = static_cast<int>(obs.agents.size());
    obs.agents.push_back(out);
    obs.parked.push_back(tr.parked ? 1 : 0);
  }
  // Shuffle so that nothing downstream can rely on the SDC or any type coming first.
  for (size_t i = obs.agents.size(); i > 1; --i) {
    const auto j = static_cast<size_t>(rng.uniform_int(0, static_cast<int>(i) - 1));
    std::swap(obs.agents[i - 1], obs.agents[j]);
    std::swap(obs.parked[i - 1], obs.parked[j]);
    if (obs.sdc_index == static_cast<int>(i - 1)) obs.sdc_index = static_cast<int>(j);
    else if (obs.sdc_index == static_cast<int>(j)) obs.sdc_index = static_cast<int>(i - 1);
  }
  return obs;
}

}  // namespace trajrobust::synth
