#include "trajrobust/summary.h"

#include <nlohmann/json.hpp>
#include <sstream>

#include "trajrobust/shard.h"

namespace trajrobust {

using shard::Column;

DatasetSummary summarize(const std::vector<std::string>& shard_paths) {
  DatasetSummary s;
  for (const auto& path : shard_paths) {
    const auto sh = Shard::open(path, Verify::kFull);
    ++s.shards;
    s.bytes += sh->file_size();
    s.scenes += sh->num_scenes();
    s.agents += sh->num_agents();
    s.map_features += sh->count(shard::Table::kFeatures);
    s.map_points += sh->count(shard::Table::kPoints);
    s.signals += sh->count(shard::Table::kSignals);
    const auto type = sh->column<uint8_t>(shard::kAgentType);
    const auto predict = sh->column<uint8_t>(shard::kAgentPredict);
    for (std::size_t a = 0; a < type.size(); ++a) {
      ++s.agents_by_type[type[a]];
      if (predict[a]) {
        ++s.targets;
        ++s.targets_by_type[type[a]];
      }
    }
    for (uint8_t v : sh->column<uint8_t>(shard::kAgentValid)) s.valid_steps += v != 0;
    for (uint8_t k : sh->column<uint8_t>(shard::kFeatureKind)) ++s.features_by_kind[k];
  }
  s.checksums_ok = true;
  return s;
}

std::string DatasetSummary::to_json() const {
  nlohmann::ordered_json j;
  j["shards"] = shards;
  j["scenes"] = scenes;
  j["agents"] = agents;
  j["targets"] = targets;
  nlohmann::ordered_json by_type, tby_type, by_kind;
  for (int t = 0; t < kAgentTypeCount; ++t) {
    by_type[std::string(agent_type_name(static_cast<AgentType>(t)))] = agents_by_type[t];
    tby_type[std::string(agent_type_name(static_cast<AgentType>(t)))] = targets_by_type[t];
  }
  for (int k = 0; k < kMapKindCount; ++k) by_kind[std::string(map_kind_name(static_cast<MapKind>(k)))] = features_by_kind[k];
  j["agents_by_type"] = by_type;
  j["targets_by_type"] = tby_type;
  j["map_features"] = map_features;
  j["map_features_by_kind"] = by_kind;
  j["map_points"] = map_points;
  j["signals"] = signals;
  j["valid_step_share"] = agents ? static_cast<double>(valid_steps) / static_cast<double>(agents * kSteps) : 0.0;
  j["bytes"] = bytes;
  j["checksums_ok"] = checksums_ok;
  return j.dump(2) + "\n";
}

std::string DatasetSummary::to_text() const {
  std::ostringstream os;
  auto breakdown = [&](const auto& counts, auto name_of) {
    std::string out;
    for (std::size_t i = 0; i < counts.size(); ++i) {
      if (counts[i] == 0) continue;
      if (!out.empty()) out += ", ";
      out += std::string(name_of(i)) + " " + std::to_string(counts[i]);
    }
    return out.empty() ? std::string() : " (" + out + ")";
  };
  auto type_name = [](std::size_t i) { return agent_type_name(static_cast<AgentType>(i)); };
  auto kind_name = [](std::size_t i) { return map_kind_name(static_cast<MapKind>(i)); };
  os << "shards        " << shards << "\n"
     << "scenes        " << scenes << "\n"
     << "agents        " << agents << breakdown(agents_by_type, type_name) << "\n"
     << "targets       " << targets << breakdown(targets_by_type, type_name) << "\n"
     << "map features  " << map_features << breakdown(features_by_kind, kind_name) << "\n"
     << "map points    " << map_points << "\n"
     << "signals       " << signals << "\n"
     << "valid steps   " << (agents ? 100.0 * valid_steps / (agents * kSteps) : 0.0) << "%\n"
     << "bytes         " << bytes << "\n"
     << "checksums     " << (checksums_ok ? "ok" : "not checked") << "\n";
  return os.str();
}

}  // namespace trajrobust
