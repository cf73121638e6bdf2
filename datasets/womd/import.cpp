// Streaming WOMD import: records -> scenes -> shards, one shard's scenes in memory.
#include <filesystem>

#include "datasets/womd/protowire.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/shard.h"

namespace trajrobust::womd {

Scene decode_record(const uint8_t* data, std::size_t size) {
  ExampleFeatures ex;
  if (is_example(data, size, ex)) return example_to_scene(ex);
  return decode_scenario(data, size);
}

ImportResult import_scenarios(const std::vector<std::string>& files, const ImportOptions& opt) {
  if (opt.scenes_per_shard == 0) throw Error("--scenes-per-shard: must be at least 1");
  std::error_code ec;
  std::filesystem::create_directories(opt.out, ec);
  if (ec) throw Error(opt.out + ": cannot create the dataset folder: " + ec.message());
  ImportResult res;
  std::vector<Scene> pending;
  const auto flush = [&] {
    if (pending.empty()) return;
    write_shard((std::filesystem::path(opt.out) / shard_file_name(res.shards)).string(), pending, opt.producer);
    ++res.shards;
    pending.clear();
  };
  std::vector<uint8_t> payload;
  for (const std::string& file : files) {
    TfRecordReader reader(file);
    ++res.files;
    while (true) {
      try {
        if (!reader.next(payload)) break;
      } catch (const RecordError& e) {
        if (!opt.skip_bad) throw;
        res.skipped.push_back(std::string(e.what()) + " (the rest of the file is skipped)");
        break;
      }
      ++res.records;
      try {
        pending.push_back(decode_record(payload.data(), payload.size()));
      } catch (const std::exception& e) {
        RecordError err(file, reader.index(), std::string(dynamic_cast<const pb::DecodeError*>(&e) ? "not a valid Scenario: " : "") + e.what());
        if (!opt.skip_bad) throw err;
        res.skipped.push_back(err.what());
        continue;
      }
      ++res.scenes;
      if (pending.size() == opt.scenes_per_shard) flush();
      if (opt.progress) opt.progress(res.records, res.bytes + reader.bytes_read());
    }
    res.bytes += reader.bytes_read();
  }
  flush();
  // The folder holds exactly this import: shards left by an earlier, larger one go.
  for (uint64_t i = res.shards;; ++i) {
    const auto stale = std::filesystem::path(opt.out) / shard_file_name(i);
    if (!std::filesystem::exists(stale)) break;
    std::filesystem::remove(stale, ec);
  }
  return res;
}

}  // namespace trajrobust::womd
