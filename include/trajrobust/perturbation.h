// Perturbations: the one list of what can be done to a model's input, with
// their parameters, what input each touches, and how each is applied to a
// batch on the fly (the dataset is never rewritten).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace trajrobust {

// What a model reads; a perturbation touches some of these, a model uses some.
enum InputBits : uint32_t {
  kInputMap = 1u << 0,                  // road features
  kInputOtherAgents = 1u << 1,          // other agents' states
  kInputTargetPast = 1u << 2,           // the target's states before the current step (and their validity)
  kInputTargetCurrentPosition = 1u << 3,
  kInputTargetVelocity = 1u << 4,
  kInputTargetHeading = 1u << 5,        // the heading that defines the agent frame
};

enum class PerturbationKind {
  kOriginal,
  kMissingRoad,
  kLateDetection,
  kNoisyHeading,
  kPositionNoise,
  kHistoryLength,
  kObservationDropout,
  kMapDropout,
  kAgentRemoval,
  kVelocityNoise,
};

struct PerturbationParam {
  std::string_view name;
  double default_value, min_value, max_value;
  bool integer;
  std::string_view help;
};

struct PerturbationSpec {
  PerturbationKind kind;
  std::string_view name;
  uint32_t touches;  // InputBits
  bool random;       // draws from the counter-based generator
  std::vector<PerturbationParam> params;
  std::string_view help;
};

// Every perturbation, in the order `trajrobust perturbations` lists them.
const std::vector<PerturbationSpec>& perturbation_specs();
const PerturbationSpec& perturbation_spec(PerturbationKind kind);

// A perturbation with its parameters resolved.
struct Perturbation {
  PerturbationKind kind = PerturbationKind::kOriginal;
  std::vector<double> values;  // one per spec parameter, in spec order
  std::string label;           // canonical text: name, or name:param=value,... for non-defaults

  const PerturbationSpec& spec() const { return perturbation_spec(kind); }
  double param(std::string_view name) const;
  uint32_t touches() const { return spec().touches; }
  // A stable 64-bit identity of (kind, values) used to key random streams.
  uint64_t stream_id() const;
};

// Parses "name" or "name:param=value[,param=value]"; throws Error naming `flag`.
Perturbation parse_perturbation(std::string_view text, std::string_view flag = "--perturbations");
// A comma-separated list where commas inside "name:a=1,b=2" belong to the parameters:
// an item starts at each name that is a known perturbation.
std::vector<Perturbation> parse_perturbation_list(std::string_view text, std::string_view flag = "--perturbations");

// `trajrobust perturbations`: the list with parameters, defaults and ranges.
std::string describe_perturbations();

}  // namespace trajrobust
