// Shard write and read throughput, the read side next to a plain memcpy of the
// same bytes, and the generator's scenes/s.
#include <benchmark/benchmark.h>

#include <cstring>
#include <filesystem>
#include <numeric>

#include "bench/bench_main.h"
#include "datasets/synthetic/generator.h"
#include "trajrobust/batch.h"
#include "trajrobust/shard.h"

namespace trajrobust {
namespace {

constexpr int kScenesPerShard = 100;

const std::vector<Scene>& scenes() {
  static const std::vector<Scene> s = [] {
    std::vector<Scene> v;
    for (int i = 0; i < kScenesPerShard; ++i) v.push_back(synth::generate_scene(42, static_cast<uint64_t>(i)));
    return v;
  }();
  return s;
}

const std::string& shard_path() {
  static const std::string p = [] {
    const auto path = (std::filesystem::temp_directory_path() / "trajrobust-bench-shard.trs").string();
    write_shard(path, scenes(), "bench");
    return path;
  }();
  return p;
}

void BM_GenerateScene(benchmark::State& state) {
  uint64_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(synth::generate_scene(7, i++));
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_GenerateScene)->Unit(benchmark::kMillisecond);

void BM_ShardEncode(benchmark::State& state) {
  const auto& s = scenes();
  std::size_t bytes = 0;
  for (auto _ : state) {
    const auto b = encode_shard(s, "bench");
    bytes = b.size();
    benchmark::DoNotOptimize(b.data());
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes * state.iterations()));
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(s.size() * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ShardEncode)->Unit(benchmark::kMillisecond);

void BM_ShardWriteFile(benchmark::State& state) {
  const auto& s = scenes();
  const auto path = (std::filesystem::temp_directory_path() / "trajrobust-bench-write.trs").string();
  for (auto _ : state) write_shard(path, s, "bench");
  state.SetBytesProcessed(static_cast<int64_t>(std::filesystem::file_size(path) * state.iterations()));
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(s.size() * state.iterations()), benchmark::Counter::kIsRate);
  std::filesystem::remove(path);
}
BENCHMARK(BM_ShardWriteFile)->Unit(benchmark::kMillisecond);

// Read in place: open (structure checks), then read every byte of every column once.
void BM_ShardReadInPlace(benchmark::State& state) {
  const auto& path = shard_path();
  uint64_t bytes = 0;
  for (auto _ : state) {
    const auto sh = Shard::open(path, Verify::kStructure);
    uint64_t acc = 0;
    bytes = 0;
    for (int c = 0; c < shard::kColumnCount; ++c) {
      const auto col = sh->column_bytes(static_cast<shard::Column>(c));
      const auto* p = reinterpret_cast<const uint64_t*>(col.data());  // columns are 64-byte aligned
      for (std::size_t i = 0; i < col.size() / 8; ++i) acc += p[i];
      for (std::size_t i = col.size() / 8 * 8; i < col.size(); ++i) acc += static_cast<uint8_t>(col[i]);
      bytes += col.size();
    }
    benchmark::DoNotOptimize(acc);
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes * state.iterations()));
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(kScenesPerShard * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ShardReadInPlace)->Unit(benchmark::kMicrosecond);

// The peer: memcpy of the same number of bytes, already in memory.
void BM_MemcpySameBytes(benchmark::State& state) {
  const auto sh = Shard::open(shard_path());
  uint64_t bytes = 0;
  for (int c = 0; c < shard::kColumnCount; ++c) bytes += sh->column_info(static_cast<shard::Column>(c)).nbytes;
  std::vector<char> src(bytes, 1), dst(bytes);
  for (auto _ : state) {
    std::memcpy(dst.data(), src.data(), bytes);
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes * state.iterations()));
}
BENCHMARK(BM_MemcpySameBytes)->Unit(benchmark::kMicrosecond);

// The path every later stage takes: open, gather every target into batches.
void BM_ShardReadBatches(benchmark::State& state) {
  const std::vector<std::string> paths = {shard_path()};
  AgentBatch batch(kDefaultBatchSize);
  uint64_t targets = 0;
  for (auto _ : state) {
    BatchReader reader(paths, kDefaultBatchSize);
    targets = 0;
    while (reader.next(batch)) targets += static_cast<uint64_t>(batch.size());
    benchmark::DoNotOptimize(batch.x.data());
  }
  state.counters["targets/s"] = benchmark::Counter(static_cast<double>(targets * state.iterations()), benchmark::Counter::kIsRate);
  state.counters["scenes/s"] = benchmark::Counter(static_cast<double>(kScenesPerShard * state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ShardReadBatches)->Unit(benchmark::kMicrosecond);

// Full verification (every checksum and value), what `validate` and `info` pay.
void BM_ShardOpenFullVerify(benchmark::State& state) {
  const auto& path = shard_path();
  for (auto _ : state) benchmark::DoNotOptimize(Shard::open(path, Verify::kFull));
  state.SetBytesProcessed(static_cast<int64_t>(std::filesystem::file_size(path) * state.iterations()));
}
BENCHMARK(BM_ShardOpenFullVerify)->Unit(benchmark::kMicrosecond);

const bool kRatios = [] {
  bench::add_ratio("shard read in place vs memcpy (>1: faster than memcpy)", "BM_ShardReadInPlace", "BM_MemcpySameBytes");
  return true;
}();

}  // namespace
}  // namespace trajrobust
