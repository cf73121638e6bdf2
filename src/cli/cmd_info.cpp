#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <iostream>
#include <thread>
#include <vector>
#include <nlohmann/json.hpp>
#include <tbb/global_control.h>

#include "kernels/isa.h"
#include "kernels/kernels.h"
#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/behaviour.h"
#include "trajrobust/predictor.h"
#include "trajrobust/shard.h"
#include "trajrobust/summary.h"
#include "trajrobust/torch_hooks.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{"info",
                        "Summarise shards (files or folders): scenes, agents, targets by type, map features\n"
                        "by kind. Every checksum is verified; a defect is an error. With --cpu: what this\n"
                        "CPU supports and which kernel set runs. With --behaviour: the targets' ground-truth\n"
                        "behaviour (Waymo's trajectory-type buckets, when turns begin, stops at stop signs and\n"
                        "signals, junctions, speed, acceleration, offset from the lane centre; docs/datasets.md).",
                        "PATH...",
                        {{"json", "", "print JSON instead of text", ""},
                         {"behaviour", "", "report the targets' ground-truth behaviour instead of the counts", ""},
                         {"cpu", "", "print the CPU's features, the kernel sets it can run and the one chosen", ""},
                         {"compute", "",
                          "print each model's multiply-accumulates per target and this machine's int8 peak, measured", ""},
                         {"threads", "N", "threads of the peak measurement (0 = all cores)", "0"}}};

// A probe's rounds: 46 G MACs with vpdpbusd, about 0.1 s a core on Zen 5.
constexpr uint64_t kProbeRounds = 30'000'000;

// The int8 peak of `threads` cores at once: each runs the probe for the same
// rounds, and the MACs of all over the wall time (the slowest core) are what
// they can do together. 0 where the CPU has neither probe's instructions.
double measured_int8_peak(int threads) {
  const kernels::Int8Probe probe = kernels::best_int8_probe();
  if (!probe.run) return 0;
  std::vector<int32_t> sink(static_cast<std::size_t>(threads));
  double best = 0;
  for (int rep = 0; rep < 3; ++rep) {  // the best of three: a noisy machine only ever slows it
    std::atomic<uint64_t> macs{0};
    const auto start = std::chrono::steady_clock::now();
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&, t] { macs += probe.run(kProbeRounds, &sink[static_cast<std::size_t>(t)]); });
    for (auto& th : pool) th.join();
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    best = std::max(best, static_cast<double>(macs.load()) / secs);
  }
  return best;
}

nlohmann::ordered_json compute_json(int threads) {
  nlohmann::ordered_json j, models;
  ModelOptions o;
  o.precision = Precision::kInt8;  // the shipped models, as a sweep runs them
  for (const auto& name : model_names()) {
    if (name == "multipath_ens") continue;  // MultiPath++'s members: data-dependent like it
    const auto m = make_predictor(name, o);
    models[name] = m->macs_per_target();
  }
  j["macs_per_target"] = models;
  j["threads"] = threads;
  j["int8_peak_macs_per_second"] = measured_int8_peak(threads);
  j["int8_peak_instructions"] = kernels::best_int8_probe().name;
  return j;
}

void print_compute(const nlohmann::ordered_json& j) {
  std::cout << "multiply-accumulates per target's forecast (0: data-dependent, or no matrix work)\n";
  for (const auto& [name, macs] : j["macs_per_target"].items()) std::cout << "  " << name << " " << macs.get<uint64_t>() << "\n";
  const double peak = j["int8_peak_macs_per_second"];
  if (peak > 0)
    std::cout << "int8 peak     " << peak / 1e9 << " GMAC/s on " << j["threads"].get<int>() << " thread(s) ("
              << j["int8_peak_instructions"].get<std::string>() << ", measured)\n";
  else
    std::cout << "int8 peak     not measured: this CPU has neither AVX-512 VNNI nor AVX2\n";
}

// What libtorch's matrix products (training, --backend torch) run on, where the build has it.
std::string blas() { return torch_available() && torch_hooks("").blas ? torch_hooks("").blas() : std::string(); }

nlohmann::ordered_json cpu_json() {
  using namespace kernels;
  const CpuInfo& c = cpu_info();
  nlohmann::ordered_json j;
  j["cpu"] = c.brand;
  j["vendor"] = c.vendor;
  j["features"] = {{"avx2", c.avx2},         {"fma", c.fma},           {"avx512f", c.avx512f},
                   {"avx512bw", c.avx512bw}, {"avx512dq", c.avx512dq}, {"avx512vl", c.avx512vl},
                   {"avx512vnni", c.avx512vnni}, {"avx512bf16", c.avx512bf16}, {"os_saves_ymm", c.os_saves_ymm},
                   {"os_saves_zmm", c.os_saves_zmm}};
  for (Isa i : supported_isas()) j["kernel_sets"].push_back(std::string(isa_name(i)));
  j["chosen"] = std::string(isa_name(active_isa()));
  const char* forced = std::getenv("TRAJROBUST_ISA");
  j["forced_by_env"] = forced != nullptr && *forced != '\0';
  if (const std::string b = blas(); !b.empty()) j["blas"] = b;
  return j;
}

void print_cpu() {
  using namespace kernels;
  const CpuInfo& c = cpu_info();
  const auto yes = [](bool b) { return b ? "yes" : "no"; };
  std::cout << "cpu           " << c.brand << " (" << c.vendor << ")\n"
            << "avx2 + fma    " << yes(c.avx2 && c.fma) << "\n"
            << "avx512        f " << yes(c.avx512f) << ", bw " << yes(c.avx512bw) << ", dq " << yes(c.avx512dq) << ", vl "
            << yes(c.avx512vl) << ", vnni " << yes(c.avx512vnni) << ", bf16 " << yes(c.avx512bf16) << "\n"
            << "os saves      ymm " << yes(c.os_saves_ymm) << ", zmm " << yes(c.os_saves_zmm) << "\n"
            << "kernel sets   ";
  for (Isa i : supported_isas()) std::cout << isa_name(i) << " ";
  const char* forced = std::getenv("TRAJROBUST_ISA");
  std::cout << "\nchosen        " << isa_name(active_isa())
            << (forced && *forced ? std::string(" (forced by TRAJROBUST_ISA=") + forced + ")" : std::string(" (the best supported)"))
            << "\n";
  if (const std::string b = blas(); !b.empty()) std::cout << "blas          " << b << "\n";
}
}  // namespace

int cmd_info(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  const bool json = args->has("json"), cpu = args->has("cpu");
  if (args->has("compute")) {
    if (cpu || !args->positional().empty()) throw UsageError("--compute: takes no PATH and no --cpu");
    const auto threads = args->integer("threads", 0, 1024);
    // 0: as many as the process may use, the limit every --threads 0 means (process.h)
    const int n = threads > 0 ? static_cast<int>(threads)
                              : static_cast<int>(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
    const auto j = compute_json(n);
    if (json) std::cout << j.dump(2) << "\n";
    else print_compute(j);
    return 0;
  }
  if (args->has("threads")) throw UsageError("--threads: only with --compute (the peak measurement's threads)");
  if (args->has("behaviour")) {
    if (cpu || args->positional().empty()) throw UsageError("--behaviour: needs a PATH and takes no --cpu");
    const auto b = summarize_behaviour(list_shards(args->positional()));
    std::cout << (json ? b.to_json() : b.to_text());
    return 0;
  }
  if (args->positional().empty() && !cpu)
    throw UsageError("needs at least one PATH (a shard file or a folder of shards), --cpu or --compute");
  if (json) {
    // One JSON document: the CPU, the data, or both under "cpu" and "data".
    nlohmann::ordered_json out;
    if (!args->positional().empty()) out = nlohmann::ordered_json::parse(summarize(list_shards(args->positional())).to_json());
    if (cpu) out = args->positional().empty() ? cpu_json() : nlohmann::ordered_json{{"cpu", cpu_json()}, {"data", out}};
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  if (cpu) print_cpu();
  if (!args->positional().empty()) std::cout << summarize(list_shards(args->positional())).to_text();
  return 0;
}

}  // namespace trajrobust::cli
