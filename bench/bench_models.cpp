// Learned-model inference: agents/s on the engine (fp32) against libtorch on
// the same weights, over the same batches, on 2 threads (TBB over batches).
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include <filesystem>

#include "bench/bench_main.h"
#include "datasets/synthetic/generator.h"
#include "trajrobust/batch.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"

namespace trajrobust {
namespace {

constexpr int kBatch = bench::kGeneratedBatch;
using bench::generated_batches;

void BM_Model(benchmark::State& state, std::string model, Backend backend) {
  const std::string weights = default_weights_dir() + "/" + model + ".safetensors";
  if (!std::filesystem::exists(weights)) {
    state.SkipWithError(("no weights at " + weights + " (make -f Makefile.ci train)").c_str());
    return;
  }
  tbb::global_control threads(tbb::global_control::max_allowed_parallelism, 2);
  const auto p = make_predictor(model, {default_weights_dir(), backend});
  const auto original = parse_perturbation("original");
  const auto& bs = generated_batches();
  uint64_t agents = 0;
  for (auto _ : state) {
    tbb::parallel_for(std::size_t{0}, bs.size(), [&](std::size_t i) {
      ModelInput in(kBatch);
      build_model_input(bs[i], original, 0, in);
      Prediction pred(kBatch, p->modes());
      p->predict(in, pred);
      benchmark::DoNotOptimize(pred.x.data());
    });
    for (const auto& b : bs) agents += static_cast<uint64_t>(b.size());
  }
  state.counters["agents/s"] = benchmark::Counter(static_cast<double>(agents), benchmark::Counter::kIsRate);
}

const bool kRegistered = [] {
  for (const char* m : {"lstm", "motioncnn", "multipath", "multipath_ens"}) {
    const std::string eng = std::string("BM_Model/engine/") + m, ref = std::string("BM_Model/torch/") + m;
    benchmark::RegisterBenchmark(eng.c_str(), BM_Model, std::string(m), Backend::kEngine)->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(ref.c_str(), BM_Model, std::string(m), Backend::kTorch)->Unit(benchmark::kMillisecond)->UseRealTime();
    bench::add_ratio(std::string("engine fp32 vs libtorch, ") + m + " (2 threads)", eng + "/real_time", ref + "/real_time");
  }
  return true;
}();

}  // namespace
}  // namespace trajrobust
