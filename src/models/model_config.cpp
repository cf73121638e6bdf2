#include "trajrobust/model_config.h"

#include <cstdlib>
#include <fstream>

#include "trajrobust/data_dir.h"
#include "trajrobust/error.h"

namespace trajrobust {

std::string architectures_path() {
  if (const char* p = std::getenv("TRAJROBUST_ARCHITECTURES"); p != nullptr && *p != '\0') return p;
  return models_dir() + "/architectures.json";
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

namespace {

LstmConfig::Input parse_lstm_feature(const std::string& name) {
  static const std::pair<const char*, LstmFeature> kNames[] = {
      {"x", LstmFeature::kX},         {"y", LstmFeature::kY},         {"heading", LstmFeature::kHeading},
      {"vx", LstmFeature::kVx},       {"vy", LstmFeature::kVy},       {"width", LstmFeature::kWidth},
      {"length", LstmFeature::kLength}, {"valid", LstmFeature::kValid}};
  for (const auto& [n, kind] : kNames)
    if (name == n) return {kind, 0};
  if (name.rfind("type_", 0) == 0)
    if (const auto t = parse_agent_type(name.substr(5))) return {LstmFeature::kType, static_cast<int>(*t)};
  throw Error("lstm architecture: unknown feature '" + name + "' (x, y, heading, vx, vy, width, length, valid, type_<agent type>)");
}

}  // namespace

LstmConfig LstmConfig::from_json(const nlohmann::json& j) {
  LstmConfig c;
  try {
    c.hidden = j.at("hidden").get<int>();
    c.layers = j.at("layers").get<int>();
    for (const auto& f : j.at("features")) c.features.push_back(parse_lstm_feature(f.get<std::string>()));
    c.position_scale = j.at("position_scale").get<float>();
    c.velocity_scale = j.at("velocity_scale").get<float>();
    c.size_scale = j.at("size_scale").get<float>();
  } catch (const std::exception& e) {
    throw Error(std::string("lstm architecture: ") + e.what());
  }
  if (c.hidden <= 0 || c.layers <= 0 || c.features.empty()) throw Error("lstm architecture: bad sizes");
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
    c.raster = parse_raster_backend(j.at("raster").get<std::string>(), "motioncnn architecture: raster");
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("motioncnn architecture: ") + e.what());
  }
  bool positive = c.stem_channels > 0 && c.stem_kernel > 0;
  for (const auto& s : c.stages) positive = positive && s.channels > 0 && s.blocks > 0 && s.stride > 0;
  if (c.stages.empty() || c.modes <= 0 || c.modes > 6 || !positive) throw Error("motioncnn architecture: bad sizes");
  if (c.stem_kernel != c.stem_stride || raster::kSize % c.stem_kernel != 0)
    throw Error("motioncnn architecture: the stem is a patchify convolution: stem_kernel = stem_stride, dividing " +
                std::to_string(raster::kSize));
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
    c.output_scale = j.at("output_scale").get<float>();
    c.log_sigma_min = j.at("log_sigma_min").get<float>();
    c.log_sigma_max = j.at("log_sigma_max").get<float>();
  } catch (const std::exception& e) {
    throw Error(std::string("multipath architecture: ") + e.what());
  }
  if (c.hidden <= 0 || c.mcg_blocks <= 0 || c.modes <= 0 || c.modes > 6 || c.decoders <= 0 || c.attention_heads <= 0 ||
      c.hidden % c.attention_heads != 0 || c.output_scale <= 0 || c.log_sigma_min >= c.log_sigma_max)
    throw Error("multipath architecture: bad sizes");
  return c;
}

}  // namespace trajrobust
