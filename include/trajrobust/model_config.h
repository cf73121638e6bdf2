// Model architectures: one definition per configuration in
// models/architectures.json, read by training, inference, tests and docs.
// Trained weights carry their configuration in their metadata, so a weights
// file is self-describing.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "trajrobust/raster.h"

namespace trajrobust {

// The configuration named `name` from models/architectures.json.
nlohmann::json architecture(const std::string& name);
std::string architectures_path();

struct LstmConfig {
  int hidden = 128, layers = 3, features = 13;
  float position_scale = 0.1f, velocity_scale = 0.1f, size_scale = 0.2f;
  static LstmConfig from_json(const nlohmann::json& j);
};

struct MotionCnnConfig {
  struct Stage {
    int channels = 16, blocks = 1, stride = 1;
  };
  int stem_channels = 16, stem_kernel = 4, stem_stride = 4, modes = 6;
  float output_scale = 10.f;
  std::vector<Stage> stages;
  // The raster the weights were trained on ("raster"; weights from before the
  // field existed were trained on the OpenCV reference).
  RasterBackend raster = RasterBackend::kOpenCv;
  int head_outputs() const;  // modes * 80 * 2 trajectory values + modes confidences
  static MotionCnnConfig from_json(const nlohmann::json& j);
};

struct MultipathConfig {
  int hidden = 64, mcg_blocks = 2, max_agents = 16, max_segments = 96, modes = 6, decoders = 1, attention_heads = 4;
  float road_radius_m = 60.f, position_scale = 0.1f, velocity_scale = 0.1f, size_scale = 0.2f;
  static MultipathConfig from_json(const nlohmann::json& j);
};

}  // namespace trajrobust
