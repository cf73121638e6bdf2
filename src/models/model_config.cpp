#include "trajrobust/model_config.h"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <stdexcept>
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

// An architecture's numbers come from a weights file's header, which may be
// anything: a whole number must be one and fit an int, a real one must fit a
// float (converting one that does not is undefined behaviour).
int whole(const nlohmann::json& j, const char* key) {
  const auto& v = j.at(key);
  const bool fits = v.is_number_unsigned() ? v.get<uint64_t>() <= static_cast<uint64_t>(std::numeric_limits<int>::max())
                    : v.is_number_integer() && v.get<int64_t>() >= std::numeric_limits<int>::min() &&
                          v.get<int64_t>() <= std::numeric_limits<int>::max();
  if (!fits) throw std::invalid_argument(std::string(key) + ": not a whole number that fits an int");
  return static_cast<int>(v.get<int64_t>());
}

float real(const nlohmann::json& j, const char* key) {
  const auto& v = j.at(key);
  if (!v.is_number() || !(std::fabs(v.get<double>()) <= std::numeric_limits<float>::max()))
    throw std::invalid_argument(std::string(key) + ": not a finite number that fits a float");
  return static_cast<float>(v.get<double>());
}

}  // namespace

LstmConfig LstmConfig::from_json(const nlohmann::json& j) {
  LstmConfig c;
  try {
    c.hidden = whole(j, "hidden");
    c.layers = whole(j, "layers");
    for (const auto& f : j.at("features")) c.features.push_back(parse_lstm_feature(f.get<std::string>()));
    c.position_scale = real(j, "position_scale");
    c.velocity_scale = real(j, "velocity_scale");
    c.size_scale = real(j, "size_scale");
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
    c.stem_channels = whole(j, "stem_channels");
    c.stem_kernel = whole(j, "stem_kernel");
    c.stem_stride = whole(j, "stem_stride");
    c.modes = whole(j, "modes");
    c.output_scale = real(j, "output_scale");
    for (const auto& s : j.at("stages")) c.stages.push_back({whole(s, "channels"), whole(s, "blocks"), whole(s, "stride")});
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
    c.hidden = whole(j, "hidden");
    c.mcg_blocks = whole(j, "mcg_blocks");
    c.max_agents = whole(j, "max_agents");
    c.max_segments = whole(j, "max_segments");
    c.modes = whole(j, "modes");
    c.decoders = whole(j, "decoders");
    c.attention_heads = whole(j, "attention_heads");
    c.road_radius_m = real(j, "road_radius_m");
    c.position_scale = real(j, "position_scale");
    c.velocity_scale = real(j, "velocity_scale");
    c.size_scale = real(j, "size_scale");
    c.output_scale = real(j, "output_scale");
    c.log_sigma_min = real(j, "log_sigma_min");
    c.log_sigma_max = real(j, "log_sigma_max");
  } catch (const std::exception& e) {
    throw Error(std::string("multipath architecture: ") + e.what());
  }
  if (c.hidden <= 0 || c.mcg_blocks <= 0 || c.modes <= 0 || c.modes > 6 || c.decoders <= 0 || c.attention_heads <= 0 ||
      c.hidden % c.attention_heads != 0 || c.output_scale <= 0 || c.log_sigma_min >= c.log_sigma_max)
    throw Error("multipath architecture: bad sizes");
  return c;
}

}  // namespace trajrobust
