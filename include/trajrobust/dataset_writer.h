// Writing a whole dataset folder from any scene producer (the generator, the
// importers): DIR/shard-00000.trs, DIR/shard-00001.trs, ...
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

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

// Streaming producers (the importers): scenes in, shards of `scenes_per_shard`
// out as they fill (each written to a temp file and renamed). finish() writes
// the last partial shard and removes stale shards an earlier, larger dataset
// left in the folder; call it also on the way out of an error, so what was
// imported before the error stays whole.
class ShardSink {
 public:
  ShardSink(std::string dir, uint32_t scenes_per_shard, std::string producer);
  void push(Scene scene);
  void finish();
  uint64_t shards() const { return shards_; }

 private:
  void flush();
  std::string dir_, producer_;
  uint32_t per_shard_;
  uint64_t shards_ = 0;
  std::vector<Scene> pending_;
};

// Removes DIR/shard-NNNNN.trs for NNNNN >= first, up to the first gap.
void remove_shards_from(const std::string& dir, uint64_t first);

}  // namespace trajrobust
