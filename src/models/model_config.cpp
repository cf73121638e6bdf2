#include "trajrobust/model_config.h"

#include <cstdlib>
#include <fstream>

#include "trajrobust/error.h"

namespace trajrobust {

std::string architectures_path() {
  if (const char* p = std::getenv("TRAJROBUST_ARCHITECTURES"); p != nullptr && *p != '\0') return p;
  return std::string(TRAJROBUST_MODELS_DIR) + "/architectures.json";
}

nlohmann::json architecture(const std::string& name) {
  const std::string path = architectures_path();
  std::ifstream f(path);
  if (!f) fail(path, "cannot open the model architectures");
  nlohmann::json all;
  try {
    all = nlohmann::json::parse(f);
  } catch (const std::exception& e) {
    fail(path, std::string("not valid JSON: ") + e.what());
  }
  if (!all.contains(name)) fail(path, "no architecture named '" + name + "'");
  return all[name];
}

LstmConfig LstmConfig::from_json(const nlohmann::json& j) {
  LstmConfig c;
  try {
    c.hidden = j.at("hidden").get<int>();
    c.layers = j.at("layers").get<int>();
    c.features = static_cast<int>(j.at("features").size());
    c.position_scale = j.at("position_scale").get<float>();
    c.velocity_scale = j.at("velocity_scale").get<float>();
    c.size_scale = j.at("size_scale").get<float>();
  } catch (const std::exception& e) {
    throw Error(std::string("lstm architecture: ") + e.what());
  }
  if (c.hidden <= 0 || c.layers <= 0 || c.features != 13) throw Error("lstm architecture: bad sizes");
  return c;
}

int MotionCnnConfig::head_outputs() const { return modes * 80 * 2 + modes; }

MotionCnnConfig MotionCnnConfig::from_json(const nlohmann::json& j) {
  MotionCnnConfig c;
  try {
    c.stem_channels = j.at("stem_channels").get<int>();
    c.stem_kernel = j.at("stem_kernel").get<int>();
    c.stem_stride = j.at("stem_stride").get<int>();
    c.modes = j.at("modes").get<int>();
    c.output_scale = j.at("output_scale").get<float>();
    for (const auto& s : j.at("stages")) c.stages.push_back({s.at("channels").get<int>(), s.at("blocks").get<int>(), s.at("stride").get<int>()});
    c.raster = parse_raster_backend(j.value("raster", std::string("opencv")), "motioncnn architecture: raster");
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("motioncnn architecture: ") + e.what());
  }
  if (c.stages.empty() || c.modes <= 0 || c.modes > 6 || c.stem_channels <= 0) throw Error("motioncnn architecture: bad sizes");
  if (c.stem_kernel != c.stem_stride || 224 % c.stem_kernel != 0)
    throw Error("motioncnn architecture: the stem is a patchify convolution: stem_kernel = stem_stride, dividing 224");
  return c;
}

MultipathConfig MultipathConfig::from_json(const nlohmann::json& j) {
  MultipathConfig c;
  try {
    c.hidden = j.at("hidden").get<int>();
    c.mcg_blocks = j.at("mcg_blocks").get<int>();
    c.max_agents = j.at("max_agents").get<int>();
    c.max_segments = j.at("max_segments").get<int>();
    c.modes = j.at("modes").get<int>();
    c.decoders = j.at("decoders").get<int>();
    c.attention_heads = j.at("attention_heads").get<int>();
    c.road_radius_m = j.at("road_radius_m").get<float>();
    c.position_scale = j.at("position_scale").get<float>();
    c.velocity_scale = j.at("velocity_scale").get<float>();
    c.size_scale = j.at("size_scale").get<float>();
  } catch (const std::exception& e) {
    throw Error(std::string("multipath architecture: ") + e.what());
  }
  if (c.hidden <= 0 || c.mcg_blocks <= 0 || c.modes <= 0 || c.modes > 6 || c.decoders <= 0 || c.attention_heads <= 0 ||
      c.hidden % c.attention_heads != 0)
    throw Error("multipath architecture: bad sizes");
  return c;
}

}  // namespace trajrobust
