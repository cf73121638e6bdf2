// Instruction-set levels the kernels are built for, what this CPU supports,
// and which one is active. The whole project compiles for baseline x86-64;
// each level's kernels are compiled under target attributes and chosen once.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace trajrobust::kernels {

enum class Isa { kScalar = 0, kAvx2 = 1, kAvx512 = 2, kAvx512Vnni = 3 };
inline constexpr int kIsaCount = 4;

std::string_view isa_name(Isa isa);

struct CpuInfo {
  std::string vendor, brand;
  bool avx2 = false, fma = false, avx512f = false, avx512bw = false, avx512dq = false, avx512vl = false,
       avx512vnni = false, avx512bf16 = false, os_saves_zmm = false, os_saves_ymm = false;
};

const CpuInfo& cpu_info();
// Every level this machine can run, lowest first.
std::vector<Isa> supported_isas();
bool isa_supported(Isa isa);

// The level in use: the best supported one, or TRAJROBUST_ISA=scalar|avx2|avx512|avx512vnni.
// A forced level this CPU cannot run, or an unknown name, throws Error.
Isa active_isa();
// For tests and benchmarks: switch the active level (throws if unsupported).
void set_active_isa(Isa isa);

}  // namespace trajrobust::kernels
