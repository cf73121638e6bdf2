#include "trajrobust/dataset_writer.h"

#include <tbb/parallel_for.h>

#include <cstdio>
#include <filesystem>
#include <vector>

#include "trajrobust/error.h"
#include "trajrobust/shard.h"

namespace trajrobust {

namespace fs = std::filesystem;

std::string shard_file_name(uint64_t index) {
  char name[32];
  std::snprintf(name, sizeof name, "shard-%05llu%s", static_cast<unsigned long long>(index),
                std::string(shard::kShardExtension).c_str());
  return name;
}

bool is_dataset_output(const std::string& name, bool is_folder) {
  const std::string ext(shard::kShardExtension);
  return !is_folder && name.rfind("shard-", 0) == 0 && name.size() > ext.size() &&
         name.compare(name.size() - ext.size(), ext.size(), ext) == 0;
}

void write_dataset(const std::string& dir, uint64_t num_scenes, const std::function<Scene(uint64_t)>& make_scene,
                   const DatasetWriteOptions& options) {
  if (num_scenes == 0) throw Error("--scenes: a dataset needs at least one scene");
  if (options.scenes_per_shard == 0) throw Error("--scenes-per-shard: must be at least 1");
  OutputDir out(dir, options.command, is_dataset_output);
  const uint64_t num_shards = (num_scenes + options.scenes_per_shard - 1) / options.scenes_per_shard;
  std::vector<Scene> scenes;
  for (uint64_t s = 0; s < num_shards; ++s) {
    const uint64_t begin = s * options.scenes_per_shard;
    const uint64_t end = std::min(num_scenes, begin + options.scenes_per_shard);
    scenes.assign(end - begin, Scene{});
    tbb::parallel_for(begin, end, [&](uint64_t i) { scenes[i - begin] = make_scene(i); });
    write_shard(out.file(shard_file_name(s)), scenes, options.producer);
    if (options.progress) options.progress(end, num_scenes);
  }
  nlohmann::ordered_json run;
  run["producer"] = options.producer;
  run["scenes"] = num_scenes;
  run["shards"] = num_shards;
  out.commit(std::move(run));
}

ShardSink::ShardSink(std::string dir, uint32_t scenes_per_shard, std::string producer, std::string command)
    : dir_(std::move(dir), std::move(command), is_dataset_output), producer_(std::move(producer)), per_shard_(scenes_per_shard) {
  if (per_shard_ == 0) throw Error("--scenes-per-shard: must be at least 1");
}

void ShardSink::push(Scene scene) {
  pending_.push_back(std::move(scene));
  ++scenes_;
  if (pending_.size() == per_shard_) flush();
}

void ShardSink::flush() {
  if (pending_.empty()) return;
  write_shard(dir_.file(shard_file_name(shards_)), pending_, producer_);
  ++shards_;
  pending_.clear();
}

void ShardSink::finish(nlohmann::ordered_json run) {
  flush();
  run["producer"] = producer_;
  run["scenes"] = scenes_;
  run["shards"] = shards_;
  dir_.commit(std::move(run));
}

}  // namespace trajrobust
