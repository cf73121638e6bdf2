// Writing a whole dataset folder from any scene producer (the generator, the
// importers): DIR/shard-00000.trs, DIR/shard-00001.trs, ...
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "trajrobust/scene.h"

namespace trajrobust {

struct DatasetWriteOptions {
  uint32_t scenes_per_shard = 100;
  std::string producer;  // stored in every shard's directory
  std::function<void(uint64_t done, uint64_t total)> progress;  // after each shard
};

std::string shard_file_name(uint64_t index);

// Calls make_scene(i) for i in [0, num_scenes), in parallel within a shard
// (so make_scene must be thread-safe and deterministic in i), and writes the
// shards in order. Shards named shard-NNNNN.trs beyond the new count, left by an
// earlier larger run, are removed at the end so the folder holds exactly this dataset.
void write_dataset(const std::string& dir, uint64_t num_scenes, const std::function<Scene(uint64_t)>& make_scene,
                   const DatasetWriteOptions& options);

}  // namespace trajrobust
