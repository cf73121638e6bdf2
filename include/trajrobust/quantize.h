// `trajrobust quantize`: post-training int8 quantisation of a learned model.
// Runs the fp32 engine on a calibration subset of the training data (clean
// and perturbed), picks each activation point's u8 range, quantises the
// planned weight matrices per output channel and writes an int8 safetensors
// file the engine loads with --precision int8 (docs/quantization.md).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "trajrobust/perturbation.h"

namespace trajrobust {

struct QuantizeConfig {
  std::string model;               // lstm, motioncnn, multipath, multipath_ens
  std::string weights;             // the fp32 weights file
  std::vector<std::string> data;   // calibration shards (the training split)
  std::string data_label;          // recorded in the metadata
  std::string out;                 // the int8 weights file to write
  uint64_t agents = 512;           // calibration targets: the first N of the data
  std::vector<Perturbation> perturbations;  // each calibration batch runs under every one
  uint64_t seed = 0;
  // Activation points quantised to one u7 digit (their inputs read at half the
  // MACs of two); every other point keeps two. Each must be a point of the model.
  std::vector<std::string> one_digit;
  // The digit search: > 0 gives every point it can one digit, largest MACs
  // first, while the minADE on `search_data`'s first `search_agents` targets
  // stays within this fraction of the fp32 model's under every perturbation.
  double digit_budget = 0;
  std::vector<std::string> search_data;
  std::string search_label;  // recorded in the metadata
  uint64_t search_agents = 512;
};

struct DigitTrial {
  std::string point;
  uint64_t macs = 0;  // on the calibration targets
  double error = 0;   // the worst relative minADE change with it (and the ones kept before it) at one digit
  bool one_digit = false;
};

struct QuantizeResult {
  int weights = 0, points = 0;  // int8 matrices, activation ranges
  uint64_t agents = 0;
  double seconds = 0;
  std::vector<std::string> one_digit;  // the file's one-digit points
  double search_error = 0;             // the search's final error (0 without a search)
  std::vector<DigitTrial> trials;
};

// The calibration perturbations by default: the original data and the study's three.
std::vector<Perturbation> default_calibration_perturbations();

// Throws Error naming the file or flag on any problem; the output is written
// to a temp file and renamed.
QuantizeResult quantize_model(const QuantizeConfig& cfg);

}  // namespace trajrobust
