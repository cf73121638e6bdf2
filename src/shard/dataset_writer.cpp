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

void write_dataset(const std::string& dir, uint64_t num_scenes, const std::function<Scene(uint64_t)>& make_scene,
                   const DatasetWriteOptions& options) {
  if (num_scenes == 0) throw Error("--scenes: a dataset needs at least one scene");
  if (options.scenes_per_shard == 0) throw Error("--scenes-per-shard: must be at least 1");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) fail(dir, "cannot create folder: " + ec.message());

  const uint64_t num_shards = (num_scenes + options.scenes_per_shard - 1) / options.scenes_per_shard;
  std::vector<Scene> scenes;
  for (uint64_t s = 0; s < num_shards; ++s) {
    const uint64_t begin = s * options.scenes_per_shard;
    const uint64_t end = std::min(num_scenes, begin + options.scenes_per_shard);
    scenes.assign(end - begin, Scene{});
    tbb::parallel_for(begin, end, [&](uint64_t i) { scenes[i - begin] = make_scene(i); });
    write_shard((fs::path(dir) / shard_file_name(s)).string(), scenes, options.producer);
    if (options.progress) options.progress(end, num_scenes);
  }
  remove_shards_from(dir, num_shards);  // stale shards of an earlier, larger dataset
}

void remove_shards_from(const std::string& dir, uint64_t first) {
  std::error_code ec;
  for (uint64_t s = first;; ++s) {
    const fs::path stale = fs::path(dir) / shard_file_name(s);
    if (!fs::exists(stale)) break;
    fs::remove(stale, ec);
  }
}

ShardSink::ShardSink(std::string dir, uint32_t scenes_per_shard, std::string producer)
    : dir_(std::move(dir)), producer_(std::move(producer)), per_shard_(scenes_per_shard) {
  if (per_shard_ == 0) throw Error("--scenes-per-shard: must be at least 1");
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) fail(dir_, "cannot create folder: " + ec.message());
}

void ShardSink::push(Scene scene) {
  pending_.push_back(std::move(scene));
  if (pending_.size() == per_shard_) flush();
}

void ShardSink::flush() {
  if (pending_.empty()) return;
  write_shard((fs::path(dir_) / shard_file_name(shards_)).string(), pending_, producer_);
  ++shards_;
  pending_.clear();
}

void ShardSink::finish() {
  flush();
  remove_shards_from(dir_, shards_);
}

}  // namespace trajrobust
