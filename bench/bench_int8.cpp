// The int8 GEMM on the models' real layer shapes, per ISA: GMAC/s and the
// the machine's int8 peak, measured here (independent register-resident
// vpdpbusd chains; each vpdpbusd is 64 MACs, and Zen 5 can issue two per
// cycle per core).
#include <benchmark/benchmark.h>

#include <random>

#include "bench/bench_main.h"
#include "kernels/kernels.h"

namespace trajrobust {
namespace {

using kernels::Isa;

// MotionCNN's layers as GEMMs (im2col): rows = output pixels, n = channels, k = inputs.
struct Shape {
  const char* name;
  int m, n, k;
};
const Shape kShapes[] = {
    {"stem_56x56_16_400", 56 * 56, 16, 400},  // patchify 4x4x25 -> 16
    {"s0_conv3x3_56x56_16_144", 56 * 56, 16, 144},
    {"s1_conv3x3_28x28_32_288", 28 * 28, 32, 288},
    {"s2_conv3x3_14x14_64_576", 14 * 14, 64, 576},
    {"s3_conv3x3_7x7_96_864", 7 * 7, 96, 864},
    {"mlp_64x64_64", 64, 64, 64},
};

void BM_Int8Gemm(benchmark::State& state, Isa isa, Shape s) {
  if (!kernels::isa_supported(isa)) {
    state.SkipWithError("ISA not supported here");
    return;
  }
  const auto& k = kernels::kernels_for(isa);
  std::mt19937 rng(1);
  std::vector<uint8_t> a(static_cast<std::size_t>(s.m) * s.k);
  std::vector<int8_t> w(static_cast<std::size_t>(s.n) * s.k);
  for (auto& v : a) v = static_cast<uint8_t>(rng() % 128);
  for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(rng() % 256) - 128);
  const auto p = kernels::pack_s8(w.data(), s.n, s.k);
  std::vector<int32_t> c(static_cast<std::size_t>(s.m) * s.n);
  kernels::GemmOut o;
  o.data = c.data();
  o.map = kernels::RowMap::dense(static_cast<std::size_t>(s.n));
  const kernels::GemmA in{a.data(), static_cast<std::size_t>(s.k), s.m};
  for (auto _ : state) {
    k.gemm_u8s8(in, p, o);
    benchmark::DoNotOptimize(c.data());
  }
  const double macs = static_cast<double>(s.m) * s.n * s.k * static_cast<double>(state.iterations());
  state.counters["GMAC/s"] = benchmark::Counter(macs / 1e9, benchmark::Counter::kIsRate);
}

// The peak: kernels::int8_peak_probe's independent vpdpbusd chains.
void BM_Int8Peak(benchmark::State& state) {
  if (!kernels::isa_supported(Isa::kAvx512Vnni)) {
    state.SkipWithError("no AVX-512 VNNI here");
    return;
  }
  uint64_t macs = 0;
  int32_t sink = 0;
  for (auto _ : state) macs += kernels::int8_peak_probe(1000, &sink);
  benchmark::DoNotOptimize(sink);
  state.counters["GMAC/s"] = benchmark::Counter(static_cast<double>(macs) / 1e9, benchmark::Counter::kIsRate);
}

const bool kRegistered = [] {
  benchmark::RegisterBenchmark("BM_Int8Peak", BM_Int8Peak)->Unit(benchmark::kMicrosecond);
  for (const Shape& s : kShapes)
    for (Isa isa : {Isa::kScalar, Isa::kAvx2, Isa::kAvx512, Isa::kAvx512Vnni}) {
      const std::string name = std::string("BM_Int8Gemm/") + std::string(kernels::isa_name(isa)) + "/" + s.name;
      benchmark::RegisterBenchmark(name.c_str(), BM_Int8Gemm, isa, s)->Unit(benchmark::kMicrosecond);
      if (isa == Isa::kAvx512Vnni)
        bench::add_ratio(std::string("int8 GEMM ") + s.name + ": vnni vs scalar", name, std::string("BM_Int8Gemm/scalar/") + s.name);
    }
  return true;
}();

}  // namespace
}  // namespace trajrobust
