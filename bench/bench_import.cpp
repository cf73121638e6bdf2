// WOMD import throughput: Scenario records built to full WOMD size (128
// tracks x 91 states, ~20 000 map points, 91 signal steps; about 1 MB each,
// like the real fixture), framed as TFRecords, imported into shards on 1 and
// 2 threads: MB/s and scenes/s.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>

#include <filesystem>
#include <random>

#include "bench/bench_main.h"
#include "datasets/synthetic/generator.h"
#include "datasets/womd/scenario_encoder.h"
#include "datasets/womd/tfrecord.h"
#include "datasets/womd/womd.h"

namespace trajrobust {
namespace {

constexpr int kRecords = 24;

// A generated scene grown to WOMD's size: up to 128 tracks, ~20 000 map points.
Scene full_size_scene(uint64_t i) {
  Scene s = synth::generate_scene(41, i);
  std::mt19937 rng(static_cast<uint32_t>(i));
  std::normal_distribution<float> jitter(0.f, 0.5f);
  const std::size_t base = s.agents.size();
  for (std::size_t k = 0; s.agents.size() < 128; ++k) {
    AgentTrack t = s.agents[k % base];
    t.id = static_cast<int32_t>(1000 + s.agents.size());
    t.predict = false;
    for (int step = 0; step < kSteps; ++step) t.x[step] += 30.f + jitter(rng), t.y[step] += jitter(rng);
    s.agents.push_back(t);
  }
  std::size_t points = 0;
  for (const auto& m : s.map) points += m.points.size();
  const std::size_t features = s.map.size();
  for (std::size_t k = 0; points < 20000; ++k) {
    MapFeature m = s.map[k % features];
    m.id = static_cast<int64_t>(100000 + s.map.size());
    for (auto& p : m.points) p.x += 200.f, p.y += 50.f * static_cast<float>(k / features + 1);
    points += m.points.size();
    s.map.push_back(std::move(m));
  }
  return s;
}

const std::string& records_file() {
  static const std::string path = [] {
    const auto p = (std::filesystem::temp_directory_path() / "trajrobust-bench-womd.tfrecord").string();
    std::vector<uint8_t> bytes;
    for (uint64_t i = 0; i < kRecords; ++i) womd::append_tfrecord(bytes, womd::encode_scenario(full_size_scene(i)));
    std::FILE* f = std::fopen(p.c_str(), "wb");
    std::fwrite(bytes.data(), 1, bytes.size(), f);
    std::fclose(f);
    return p;
  }();
  return path;
}

void BM_ImportWomd(benchmark::State& state) {
  const std::string& file = records_file();
  const int threads = static_cast<int>(state.range(0));
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  womd::ImportOptions opt;
  opt.out = (std::filesystem::temp_directory_path() / "trajrobust-bench-womd-out").string();
  opt.scenes_per_shard = 8;
  uint64_t bytes = 0, scenes = 0;
  for (auto _ : state) {
    const auto res = womd::import_scenarios({file}, opt);
    bytes += res.bytes;
    scenes += res.scenes;
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes));
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(scenes), benchmark::Counter::kIsRate);
  state.counters["MB/record"] = static_cast<double>(std::filesystem::file_size(file)) / kRecords / 1e6;
}

const bool kRegistered = [] {
  benchmark::RegisterBenchmark("BM_ImportWomd", BM_ImportWomd)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
  bench::add_ratio("WOMD import scaling, 2 threads vs 1", "BM_ImportWomd/2/real_time", "BM_ImportWomd/1/real_time");
  return true;
}();

}  // namespace
}  // namespace trajrobust
