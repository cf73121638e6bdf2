// The perturbation list and its parser: the one place a perturbation's name,
// parameters and touched inputs are defined.
#include <algorithm>
#include <charconv>
#include <cstring>
#include <cmath>
#include <sstream>

#include "kernels/rng_spec.h"
#include "trajrobust/error.h"
#include "trajrobust/perturbation.h"

namespace trajrobust {

const std::vector<PerturbationSpec>& perturbation_specs() {
  using K = PerturbationKind;
  static const std::vector<PerturbationSpec> specs = {
      {K::kOriginal, "original", 0, false, {}, "the input as recorded"},
      {K::kMissingRoad, "missing_road", kInputMap, false, {}, "the model input has no map features at all"},
      {K::kLateDetection, "late_detection", kInputTargetPast, false, {},
       "only the target's current observation is valid; all its history steps are invalid"},
      {K::kNoisyHeading, "noisy_heading", kInputTargetHeading, true,
       {{"deg", 90, -360, 360, false, "offset added to the target's last observed heading, degrees"},
        {"sigma_deg", 0, 0, 360, false, "standard deviation of Gaussian heading noise added on top, degrees"}},
       "the target's last observed heading is wrong before the frame transform, so the whole scene is rotated"},
      {K::kPositionNoise, "position_noise", kInputTargetPast | kInputTargetCurrentPosition, true,
       {{"sigma", 0.5, 0, 100, false, "standard deviation per axis, metres"}},
       "Gaussian noise on the target's observed positions (history and current)"},
      {K::kHistoryLength, "history_length", kInputTargetPast, false,
       {{"k", 1, 1, 11, true, "observations kept, counting the current one"}},
       "only the target's last K observations stay valid (late_detection is K = 1)"},
      {K::kObservationDropout, "observation_dropout", kInputTargetPast, true,
       {{"p", 0.3, 0, 1, false, "probability that a past observation is dropped"}},
       "each of the target's past observations is dropped independently (the current one is kept)"},
      {K::kMapDropout, "map_dropout", kInputMap, true,
       {{"fraction", 0.5, 0, 1, false, "share of map features removed"}},
       "a random share of map features is removed"},
      {K::kAgentRemoval, "agent_removal", kInputOtherAgents, true,
       {{"fraction", 0.5, 0, 1, false, "share of the other agents removed"}},
       "a random share of the other agents is removed from the target's context"},
      {K::kVelocityNoise, "velocity_noise", kInputTargetVelocity | kInputTargetPast, true,
       {{"sigma", 0.5, 0, 100, false, "standard deviation per axis, m/s"}},
       "Gaussian noise on the target's observed velocities"},
  };
  return specs;
}

const PerturbationSpec& perturbation_spec(PerturbationKind kind) {
  for (const auto& s : perturbation_specs())
    if (s.kind == kind) return s;
  throw Error("internal: unknown perturbation kind");
}

double Perturbation::param(std::string_view name) const {
  const auto& params = spec().params;
  for (std::size_t i = 0; i < params.size(); ++i)
    if (params[i].name == name) return values[i];
  throw Error("internal: perturbation " + std::string(spec().name) + " has no parameter " + std::string(name));
}

uint64_t Perturbation::stream_id() const {
  uint64_t h = kernels::rng::mix64(static_cast<uint64_t>(kind) + 1);
  for (double v : values) {
    uint64_t bits = 0;
    static_assert(sizeof bits == sizeof v);
    std::memcpy(&bits, &v, sizeof v);
    h = kernels::rng::mix64(h ^ bits);
  }
  return h;
}

namespace {

std::string format_value(double v) {
  std::ostringstream os;
  os.precision(12);
  os << v;
  return os.str();
}

}  // namespace

Perturbation parse_perturbation(std::string_view text, std::string_view flag) {
  const std::string where(flag);
  const auto colon = text.find(':');
  const std::string_view name = text.substr(0, colon);
  const PerturbationSpec* spec = nullptr;
  for (const auto& s : perturbation_specs())
    if (s.name == name) spec = &s;
  if (spec == nullptr)
    throw Error(where + ": unknown perturbation '" + std::string(name) + "' (trajrobust perturbations lists them)");
  Perturbation p;
  p.kind = spec->kind;
  for (const auto& prm : spec->params) p.values.push_back(prm.default_value);
  std::vector<bool> given(spec->params.size(), false);
  if (colon != std::string_view::npos) {
    std::string_view rest = text.substr(colon + 1);
    if (rest.empty()) throw Error(where + ": '" + std::string(text) + "' has ':' but no parameters");
    while (!rest.empty()) {
      const auto comma = rest.find(',');
      const std::string_view item = rest.substr(0, comma);
      rest = comma == std::string_view::npos ? std::string_view{} : rest.substr(comma + 1);
      const auto eq = item.find('=');
      if (eq == std::string_view::npos)
        throw Error(where + ": '" + std::string(item) + "' in '" + std::string(text) + "' is not param=value");
      const std::string_view key = item.substr(0, eq), val = item.substr(eq + 1);
      std::size_t idx = spec->params.size();
      for (std::size_t i = 0; i < spec->params.size(); ++i)
        if (spec->params[i].name == key) idx = i;
      if (idx == spec->params.size()) {
        std::string known;
        for (const auto& prm : spec->params) known += (known.empty() ? "" : ", ") + std::string(prm.name);
        throw Error(where + ": " + std::string(name) + " has no parameter '" + std::string(key) + "'" +
                    (known.empty() ? " (it takes none)" : " (it takes " + known + ")"));
      }
      if (given[idx]) throw Error(where + ": " + std::string(name) + ": parameter '" + std::string(key) + "' given twice");
      double v = 0;
      const auto [ptr, ec] = std::from_chars(val.data(), val.data() + val.size(), v);
      if (val.empty() || ec != std::errc() || ptr != val.data() + val.size() || !std::isfinite(v))
        throw Error(where + ": " + std::string(name) + ": " + std::string(key) + "='" + std::string(val) + "' is not a number");
      const auto& prm = spec->params[idx];
      if (v < prm.min_value || v > prm.max_value)
        throw Error(where + ": " + std::string(name) + ": " + std::string(key) + "=" + std::string(val) + " is out of range [" +
                    format_value(prm.min_value) + ", " + format_value(prm.max_value) + "]");
      if (prm.integer && v != std::floor(v))
        throw Error(where + ": " + std::string(name) + ": " + std::string(key) + " must be a whole number");
      p.values[idx] = v;
      given[idx] = true;
    }
  }
  // Canonical label: the name plus every parameter that differs from its default.
  p.label = std::string(spec->name);
  std::string args;
  for (std::size_t i = 0; i < spec->params.size(); ++i)
    if (p.values[i] != spec->params[i].default_value)
      args += (args.empty() ? "" : ",") + std::string(spec->params[i].name) + "=" + format_value(p.values[i]);
  if (!args.empty()) p.label += ":" + args;
  return p;
}

std::vector<Perturbation> parse_perturbation_list(std::string_view text, std::string_view flag) {
  // Split at commas; a piece with '=' but no ':' continues the previous item's
  // parameters ("noisy_heading:deg=45,sigma_deg=5").
  std::vector<std::string> items;
  std::size_t start = 0;
  while (start <= text.size()) {
    const auto comma = std::min(text.find(',', start), text.size());
    const std::string_view piece = text.substr(start, comma - start);
    const bool continues = piece.find('=') != std::string_view::npos && piece.find(':') == std::string_view::npos;
    if (continues && !items.empty()) items.back() += "," + std::string(piece);
    else items.emplace_back(piece);
    start = comma + 1;
  }
  std::vector<Perturbation> out;
  for (const auto& item : items) {
    if (item.empty()) throw Error(std::string(flag) + ": empty item in '" + std::string(text) + "'");
    Perturbation p = parse_perturbation(item, flag);
    for (const auto& q : out)
      if (q.label == p.label) throw Error(std::string(flag) + ": '" + p.label + "' listed twice");
    out.push_back(std::move(p));
  }
  return out;
}

std::string describe_perturbations() {
  std::ostringstream os;
  os << "perturbations (use as NAME or NAME:param=value[,param=value]):\n";
  for (const auto& s : perturbation_specs()) {
    os << "\n  " << s.name << "\n      " << s.help << "\n";
    for (const auto& p : s.params)
      os << "      " << p.name << " = " << format_value(p.default_value) << "  [" << format_value(p.min_value) << ", "
         << format_value(p.max_value) << "]  " << p.help << "\n";
  }
  return os.str();
}

}  // namespace trajrobust
