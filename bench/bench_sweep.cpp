// The sweep's hot path: frame transform + perturbation + CV + metrics, SIMD
// against the scalar twin in the same run, and the whole sweep on 1 and 2 threads.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <filesystem>

#include "bench/bench_main.h"
#include "datasets/synthetic/generator.h"
#include "kernels/kernels.h"
#include "trajrobust/batch.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/metrics.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"
#include "trajrobust/sweep.h"

namespace trajrobust {
namespace {

constexpr int kBenchScenes = 200;
const char* const kPerturbations[] = {"original",       "missing_road",        "late_detection", "noisy_heading",
                                      "position_noise", "observation_dropout", "velocity_noise"};

const std::string& dataset() {
  static const std::string dir = [] {
    const auto d = (std::filesystem::temp_directory_path() / "trajrobust-bench-sweep").string();
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 100;
    write_dataset(d, kBenchScenes, [](uint64_t i) { return synth::generate_scene(11, i); }, opt);
    return d;
  }();
  return dir;
}

const std::vector<AgentBatch>& batches() {
  static const std::vector<AgentBatch> all = [] {
    std::vector<AgentBatch> v;
    BatchReader reader(list_shards({dataset()}), kDefaultBatchSize);
    AgentBatch b(kDefaultBatchSize);
    while (reader.next(b)) v.push_back(b);
    return v;
  }();
  return all;
}

// One thread: per batch, build the perturbed input, predict with CV, map back, score.
void BM_TargetPath(benchmark::State& state, kernels::Isa isa, const char* perturbation) {
  if (!kernels::isa_supported(isa)) {
    state.SkipWithError("ISA not supported on this CPU");
    return;
  }
  const kernels::Isa before = kernels::active_isa();
  kernels::set_active_isa(isa);
  const auto p = parse_perturbation(perturbation);
  const auto cv = make_predictor("cv");
  ModelInput in(kDefaultBatchSize);
  Prediction pred(kDefaultBatchSize, 1);
  std::vector<TrajectoryMetrics> m(kDefaultBatchSize);
  uint64_t targets = 0;
  for (auto _ : state) {
    for (const auto& b : batches()) {
      build_model_input(b, p, 1, in);
      cv->predict(in, pred);
      pred.to_world(in);
      compute_metrics(b, in, pred, MetricCompat::kStandard, m.data());
      targets += static_cast<uint64_t>(b.size());
    }
    benchmark::DoNotOptimize(m.data());
  }
  state.counters["trajectories/s"] = benchmark::Counter(static_cast<double>(targets), benchmark::Counter::kIsRate);
  kernels::set_active_isa(before);
}

void BM_Sweep(benchmark::State& state) {
  const auto threads = static_cast<std::size_t>(state.range(0));
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
  SweepConfig cfg;
  cfg.shards = list_shards({dataset()});
  cfg.models = {"cv"};
  cfg.perturbations = parse_perturbation_list("original,missing_road,late_detection,noisy_heading,position_noise");
  std::size_t n = 0;
  for (auto _ : state) n = run_sweep(cfg).size();
  state.counters["trajectories/s"] = benchmark::Counter(static_cast<double>(n * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Sweep)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

const bool kRegistered = [] {
  const kernels::Isa best = kernels::supported_isas().back();
  const std::string best_name(kernels::isa_name(best));
  for (const char* p : kPerturbations) {
    const std::string scalar = std::string("BM_TargetPath/scalar/") + p, simd = "BM_TargetPath/" + best_name + "/" + p;
    benchmark::RegisterBenchmark(scalar.c_str(), BM_TargetPath, kernels::Isa::kScalar, p)->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(simd.c_str(), BM_TargetPath, best, p)->Unit(benchmark::kMillisecond);
    bench::add_ratio(std::string("SIMD speed-up, ") + p + " (scalar / " + best_name + ")", simd, scalar);
  }
  bench::add_ratio("sweep scaling, 2 threads vs 1", "BM_Sweep/2/real_time", "BM_Sweep/1/real_time");
  return true;
}();

}  // namespace
}  // namespace trajrobust
