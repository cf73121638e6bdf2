// Streaming WOMD import: records -> scenes -> shards, one shard's scenes in memory.
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>

#include <filesystem>
#include <memory>
#include <optional>

#include "datasets/womd/import_internal.h"
#include "datasets/womd/protowire.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"
#include "trajrobust/cluster.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/shard.h"

namespace trajrobust::womd {

Scene decode_record(const uint8_t* data, std::size_t size) {
  ExampleFeatures ex;
  if (is_example(data, size, ex)) return example_to_scene(ex);
  return decode_scenario(data, size);
}

std::string decode_error(const std::string& file, uint64_t record, const std::exception& e) {
  return RecordError(file, record, std::string(dynamic_cast<const pb::DecodeError*>(&e) ? "not a valid Scenario: " : "") + e.what())
      .what();
}

namespace {

// One record on its way through the pipeline.
struct Item {
  std::string file;
  uint64_t record = 0;
  std::vector<uint8_t> payload;
  std::optional<Scene> scene;
  std::string error;       // a record that is not a valid scene
  std::string framing;     // a framing error: the rest of the file is skipped
  bool fatal = false;      // without --skip-bad: stop here
};

}  // namespace

ImportResult import_scenarios(const std::vector<std::string>& files, const ImportOptions& opt) {
  if (opt.agree && cluster().distributed()) return import_on_ranks(files, opt);
  ImportResult res;
  ShardSink sink(opt.out, opt.scenes_per_shard, opt.producer, "import-womd");

  // Read (serial, in file order) -> decode (parallel) -> shard (serial, in order):
  // a bounded number of records in flight, so memory stays flat.
  std::size_t next_file = 0;
  std::unique_ptr<TfRecordReader> reader;
  uint64_t bytes_done = 0;
  bool stop_reading = false;        // a fatal framing error: nothing after it can be trusted
  std::optional<std::string> fatal;  // the first fatal record, in record order
  const std::size_t tokens = 4 * static_cast<std::size_t>(tbb::this_task_arena::max_concurrency());
  tbb::parallel_pipeline(
      tokens,
      tbb::make_filter<void, std::shared_ptr<Item>>(tbb::filter_mode::serial_in_order,
                                                    [&](tbb::flow_control& fc) -> std::shared_ptr<Item> {
        while (true) {
          if (stop_reading) {
            fc.stop();
            return nullptr;
          }
          if (!reader) {
            if (next_file == files.size()) {
              fc.stop();
              return nullptr;
            }
            reader = std::make_unique<TfRecordReader>(files[next_file++]);
            ++res.files;
          }
          auto item = std::make_shared<Item>();
          item->file = files[next_file - 1];
          try {
            if (!reader->next(item->payload)) {
              bytes_done += reader->bytes_read();
              reader.reset();
              continue;
            }
          } catch (const RecordError& e) {
            item->framing = e.what();
            item->fatal = !opt.skip_bad;
            stop_reading = item->fatal;
            bytes_done += reader->bytes_read();
            reader.reset();
            return item;
          }
          item->record = reader->index();
          return item;
        }
      }) &
      tbb::make_filter<std::shared_ptr<Item>, std::shared_ptr<Item>>(tbb::filter_mode::parallel, [&](std::shared_ptr<Item> item) {
        if (!item->framing.empty()) return item;
        try {
          item->scene = decode_record(item->payload.data(), item->payload.size());
        } catch (const std::exception& e) {
          item->error = decode_error(item->file, item->record, e);
          item->fatal = !opt.skip_bad;
        }
        item->payload = {};
        return item;
      }) &
      tbb::make_filter<std::shared_ptr<Item>, void>(tbb::filter_mode::serial_in_order, [&](std::shared_ptr<Item> item) {
        if (fatal) return;  // after the first fatal record nothing more is imported
        if (!item->framing.empty()) {
          if (item->fatal) fatal = item->framing;
          else res.skipped.push_back(item->framing + kRestSkipped);
          return;
        }
        ++res.records;
        if (!item->error.empty()) {
          if (item->fatal) fatal = item->error;
          else res.skipped.push_back(item->error);
          return;
        }
        sink.push(std::move(*item->scene));
        ++res.scenes;
        if (opt.progress) opt.progress(res.records, bytes_done);
      }));
  res.bytes = bytes_done + (reader ? reader->bytes_read() : 0);
  if (fatal) throw Error(*fatal);  // the folder stays as it was: the dataset is all the records or nothing
  nlohmann::ordered_json run;
  run["input_files"] = res.files;
  run["records"] = res.records;
  run["skipped"] = res.skipped.size();
  sink.finish(std::move(run));
  res.shards = sink.shards();
  return res;
}

}  // namespace trajrobust::womd
