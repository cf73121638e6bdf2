// Writing a whole dataset folder from any scene producer (the generator, the
// importers): DIR/shard-00000.trs, DIR/shard-00001.trs, ... and DIR/run.json.
// The folder is an OutputDir: it replaces DIR whole when the last shard is written,
// so a kill or an error leaves the previous dataset (or none), never a mix.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "trajrobust/io.h"
#include "trajrobust/scene.h"

namespace trajrobust {

struct DatasetWriteOptions {
  uint32_t scenes_per_shard = 100;
  std::string producer;  // stored in every shard's directory
  std::string command = "generate";  // run.json's "command"
  std::function<void(uint64_t done, uint64_t total)> progress;  // after each shard
};

std::string shard_file_name(uint64_t index);

// Calls make_scene(i) for i in [0, num_scenes), in parallel within a shard
// (so make_scene must be thread-safe and deterministic in i), and writes the
// shards in order; the folder then holds exactly this dataset.
void write_dataset(const std::string& dir, uint64_t num_scenes, const std::function<Scene(uint64_t)>& make_scene,
                   const DatasetWriteOptions& options);

// Streaming producers (the importers): scenes in, shards of `scenes_per_shard`
// out as they fill. finish() writes the last partial shard and puts the folder
// in place; destroyed without finish() (an error), it leaves DIR as it was.
class ShardSink {
 public:
  ShardSink(std::string dir, uint32_t scenes_per_shard, std::string producer, std::string command);
  void push(Scene scene);
  void finish(nlohmann::ordered_json run = nlohmann::ordered_json::object());
  uint64_t shards() const { return shards_; }
  uint64_t scenes() const { return scenes_; }

 private:
  void flush();
  OutputDir dir_;
  std::string producer_;
  uint32_t per_shard_;
  uint64_t shards_ = 0, scenes_ = 0;
  std::vector<Scene> pending_;
};

// The entries a dataset folder holds: shard-NNNNN.trs (and run.json).
bool is_dataset_output(const std::string& name, bool is_folder);

}  // namespace trajrobust
