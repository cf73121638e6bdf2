// Perturb a batch's targets and move them into their agent frames.
#include "trajrobust/model_input.h"

#include <cmath>
#include <cstring>
#include <numbers>

#include "kernels/rng_spec.h"
#include "trajrobust/error.h"

namespace trajrobust {

namespace {

using kernels::rng::mix64;

// Purposes: separate random streams for the separate quantities one perturbation draws.
enum Purpose : uint32_t { kNoiseX = 1, kNoiseY, kNoiseVx, kNoiseVy, kNoiseHeading, kDropout, kMapKeep, kAgentKeep };

uint64_t hash_string(std::string_view s) {
  uint64_t h = 0xCBF29CE484222325ull;  // FNV-1a, then mixed
  for (char c : s) h = (h ^ static_cast<uint8_t>(c)) * 0x100000001B3ull;
  return mix64(h);
}

float wrap_angle(float a) {
  constexpr float kPi = std::numbers::pi_v<float>;
  a = std::fmod(a + kPi, 2 * kPi);
  if (a < 0) a += 2 * kPi;
  return a - kPi;
}

}  // namespace

kernels::RngKey perturbation_key(uint64_t seed, std::string_view scenario_id, int64_t entity, uint64_t stream,
                                 uint32_t purpose) {
  uint64_t h = mix64(seed);
  h = mix64(h ^ hash_string(scenario_id));
  h = mix64(h ^ static_cast<uint64_t>(entity));
  h = mix64(h ^ stream);
  h = mix64(h ^ purpose);
  return {static_cast<uint32_t>(h), static_cast<uint32_t>(h >> 32)};
}

ModelInput::ModelInput(int capacity) {
  const auto n = static_cast<std::size_t>(capacity);
  frame.resize(n);
  frame_heading.resize(n);
  last_observed.resize(n);
  for (auto* v : {&x, &y, &heading, &vx, &vy}) v->assign(n * kHistorySteps, 0.f);
  valid.assign(n * kHistorySteps, 0);
}

bool ModelInput::map_removed() const { return perturbation.kind == PerturbationKind::kMissingRoad; }

bool ModelInput::keep_map_feature(int slot, uint32_t feature) const {
  if (map_removed()) return false;
  if (perturbation.kind != PerturbationKind::kMapDropout) return true;
  const auto key = perturbation_key(seed, batch->scenario_id(slot), 0, perturbation.stream_id(), kMapKeep);
  return kernels::rng::uniform(key.lo, key.hi, feature) >= perturbation.param("fraction");
}

bool ModelInput::keep_other_agent(int slot, uint32_t agent) const {
  if (perturbation.kind != PerturbationKind::kAgentRemoval) return true;
  const auto key = perturbation_key(seed, batch->scenario_id(slot), 0, perturbation.stream_id(), kAgentKeep);
  return kernels::rng::uniform(key.lo, key.hi, agent) >= perturbation.param("fraction");
}

void build_model_input(const AgentBatch& batch, const Perturbation& p, uint64_t seed, ModelInput& out) {
  const auto& k = kernels::kernels();
  out.batch = &batch;
  out.perturbation = p;
  out.seed = seed;
  constexpr int kCur = kCurrentStep;
  // The perturbed world-frame history of one target, before the frame transform.
  alignas(64) float wx[kHistorySteps], wy[kHistorySteps], wh[kHistorySteps], wvx[kHistorySteps], wvy[kHistorySteps];
  alignas(64) uint8_t ok[kHistorySteps];
  const uint64_t stream = p.stream_id();

  for (int s = 0; s < batch.capacity(); ++s) {
    if (s >= batch.size()) {
      out.last_observed[s] = -1;
      continue;
    }
    const std::size_t src = batch.at(s, 0);
    std::memcpy(wx, &batch.x[src], sizeof wx);
    std::memcpy(wy, &batch.y[src], sizeof wy);
    std::memcpy(wh, &batch.heading[src], sizeof wh);
    std::memcpy(wvx, &batch.vx[src], sizeof wvx);
    std::memcpy(wvy, &batch.vy[src], sizeof wvy);
    for (int t = 0; t < kHistorySteps; ++t) ok[t] = batch.valid[src + t] != 0;
    const std::string_view scenario = p.spec().random ? batch.scenario_id(s) : std::string_view{};
    const int64_t agent = p.spec().random ? batch.agent_id(s) : 0;
    auto key = [&](uint32_t purpose) { return perturbation_key(seed, scenario, agent, stream, purpose); };

    switch (p.kind) {
      case PerturbationKind::kLateDetection:
      case PerturbationKind::kHistoryLength: {
        const int keep = p.kind == PerturbationKind::kLateDetection ? 1 : static_cast<int>(p.param("k"));
        for (int t = 0; t < kHistorySteps - keep; ++t) ok[t] = 0;
        break;
      }
      case PerturbationKind::kObservationDropout:
        k.dropout(ok, kCur, key(kDropout), 0, static_cast<float>(p.param("p")));  // the current step is kept
        break;
      case PerturbationKind::kPositionNoise: {
        const auto sigma = static_cast<float>(p.param("sigma"));
        k.add_gaussian(wx, ok, kHistorySteps, key(kNoiseX), 0, sigma);
        k.add_gaussian(wy, ok, kHistorySteps, key(kNoiseY), 0, sigma);
        break;
      }
      case PerturbationKind::kVelocityNoise: {
        const auto sigma = static_cast<float>(p.param("sigma"));
        k.add_gaussian(wvx, ok, kHistorySteps, key(kNoiseVx), 0, sigma);
        k.add_gaussian(wvy, ok, kHistorySteps, key(kNoiseVy), 0, sigma);
        break;
      }
      default: break;  // map and agent perturbations act on the context; noisy_heading on the frame below
    }

    int last = -1;
    for (int t = kCur; t >= 0; --t)
      if (ok[t]) {
        last = t;
        break;
      }
    out.last_observed[s] = static_cast<int8_t>(last);
    if (last < 0) {
      std::memset(&out.valid[out.at(s, 0)], 0, kHistorySteps);
      continue;
    }
    if (p.kind == PerturbationKind::kNoisyHeading) {
      // The study's perturbation: the last observed heading is off before the frame transform.
      constexpr double kDeg = std::numbers::pi / 180.0;
      float offset = static_cast<float>(p.param("deg") * kDeg);
      const double sigma = p.param("sigma_deg");
      if (sigma > 0) offset += static_cast<float>(sigma * kDeg) * kernels::rng::normal(key(kNoiseHeading).lo, key(kNoiseHeading).hi, 0);
      wh[last] = wrap_angle(wh[last] + offset);
    }
    const float h = wh[last];
    const kernels::Frame f{wx[last], wy[last], std::cos(h), std::sin(h)};
    out.frame[s] = f;
    out.frame_heading[s] = h;
    const std::size_t dst = out.at(s, 0);
    k.to_frame(wx, wy, &out.x[dst], &out.y[dst], kHistorySteps, f);
    k.rotate(wvx, wvy, &out.vx[dst], &out.vy[dst], kHistorySteps, f.cos_h, -f.sin_h);
    for (int t = 0; t < kHistorySteps; ++t) {
      out.valid[dst + t] = ok[t];
      out.heading[dst + t] = ok[t] ? wrap_angle(wh[t] - h) : 0.f;
      if (!ok[t]) out.x[dst + t] = out.y[dst + t] = out.vx[dst + t] = out.vy[dst + t] = 0.f;
    }
  }
}

}  // namespace trajrobust
