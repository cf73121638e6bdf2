// What `trajrobust info` reports about a set of shards.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "trajrobust/types.h"

namespace trajrobust {

struct DatasetSummary {
  uint64_t shards = 0, scenes = 0, agents = 0, targets = 0;
  uint64_t map_features = 0, map_points = 0, signals = 0, bytes = 0;
  uint64_t valid_steps = 0;  // over all agents and steps
  std::array<uint64_t, kAgentTypeCount> agents_by_type{};
  std::array<uint64_t, kAgentTypeCount> targets_by_type{};
  std::array<uint64_t, kMapKindCount> features_by_kind{};
  bool checksums_ok = false;  // every column checked (Verify::kFull) and matched

  std::string to_json() const;
  std::string to_text() const;
};

// Opens every shard fully verified; throws on the first defect.
DatasetSummary summarize(const std::vector<std::string>& shard_paths);

}  // namespace trajrobust
