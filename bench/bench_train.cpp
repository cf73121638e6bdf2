// Training, one epoch (its steps and its validation) per model, both ways in the
// same run: the tuned path `trajrobust train` and `reproduce` use, and the
// reference of libtorch's defaults (TrainConfig::libtorch_defaults: how
// training ran until 2026-12-18). The ratio is the tuned path's speed-up in
// samples per second.
#include <benchmark/benchmark.h>

#include <filesystem>

#include "bench/bench_main.h"
#include "datasets/synthetic/generator.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/io.h"
#include "trajrobust/shard.h"
#include "trajrobust/train.h"

namespace trajrobust {
namespace {

namespace fs = std::filesystem;

// 100 training scenes (about 800 targets) and 30 validation scenes, seeds of their own.
const fs::path& data_dir() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / "trajrobust-bench-train";
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 50;
    write_dataset((d / "train").string(), 100, [](uint64_t i) { return synth::generate_scene(61, i); }, opt);
    write_dataset((d / "val").string(), 30, [](uint64_t i) { return synth::generate_scene(62, i); }, opt);
    return d;
  }();
  return dir;
}

void BM_TrainEpoch(benchmark::State& state, const char* model, bool reference) {
  data_dir();  // generated once, outside the first timed epoch
  TrainConfig cfg;
  cfg.model = model;
  cfg.train = list_shards({(data_dir() / "train").string()});
  cfg.val = list_shards({(data_dir() / "val").string()});
  cfg.out = (data_dir() / (std::string(model) + (reference ? ".reference" : ".tuned") + ".safetensors")).string();
  cfg.epochs = 1;
  cfg.seed = 1;
  cfg.libtorch_defaults = reference;
  std::size_t targets = 0;
  for (auto _ : state) {
    fs::remove(cfg.out);
    remove_checkpoint(cfg.out);  // no resuming
    train_model(cfg);
  }
  for (const auto& p : cfg.train) targets += Shard::open(p, Verify::kStructure)->target_agents().size();
  state.counters["samples/s"] =
      benchmark::Counter(static_cast<double>(targets * static_cast<std::size_t>(state.iterations())), benchmark::Counter::kIsRate);
}

const bool kRegistered = [] {
  for (const char* model : {"lstm", "motioncnn", "multipath"}) {
    const std::string tuned = std::string("BM_TrainEpoch/") + model + "/tuned", ref = std::string("BM_TrainEpoch/") + model + "/libtorch_defaults";
    for (const auto& [name, reference] : {std::pair{tuned, false}, std::pair{ref, true}})
      benchmark::RegisterBenchmark(name.c_str(), BM_TrainEpoch, model, reference)
          ->Unit(benchmark::kSecond)
          ->UseRealTime()
          ->Iterations(1);
    bench::add_ratio(std::string("training epoch ") + model + ": tuned vs libtorch defaults", tuned + "/iterations:1/real_time",
                     ref + "/iterations:1/real_time");
  }
  return true;
}();

}  // namespace
}  // namespace trajrobust
