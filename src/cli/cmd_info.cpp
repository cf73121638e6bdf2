#include <cstdlib>
#include <iostream>

#include "kernels/isa.h"
#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "trajrobust/shard.h"
#include "trajrobust/summary.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{"info",
                        "Summarise shards (files or folders): scenes, agents, targets by type, map features\n"
                        "by kind. Every checksum is verified; a defect is an error. With --cpu: what this\n"
                        "CPU supports and which kernel set runs.",
                        "PATH...",
                        {{"json", "", "print JSON instead of text", ""},
                         {"cpu", "", "print the CPU's features, the kernel sets it can run and the one chosen", ""}}};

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
}
}  // namespace

int cmd_info(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  if (args->has("cpu")) {
    print_cpu();
    if (args->positional().empty()) return 0;
  }
  if (args->positional().empty()) throw UsageError("needs at least one PATH (a shard file or a folder of shards), or --cpu");
  const DatasetSummary s = summarize(list_shards(args->positional()));
  std::cout << (args->has("json") ? s.to_json() : s.to_text());
  return 0;
}

}  // namespace trajrobust::cli
