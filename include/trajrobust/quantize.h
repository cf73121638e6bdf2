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
};

struct QuantizeResult {
  int weights = 0, points = 0;  // int8 matrices, activation ranges
  uint64_t agents = 0;
  double seconds = 0;
};

// The calibration perturbations by default: the original data and the study's three.
std::vector<Perturbation> default_calibration_perturbations();

// Throws Error naming the file or flag on any problem; the output is written
// to a temp file and renamed.
QuantizeResult quantize_model(const QuantizeConfig& cfg);

}  // namespace trajrobust
