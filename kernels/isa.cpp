#include "kernels/isa.h"

#include <cpuid.h>

#include <array>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <mutex>

#include "trajrobust/error.h"

namespace trajrobust::kernels {

namespace {

constexpr std::array<std::string_view, kIsaCount> kIsaNames = {"scalar", "avx2", "avx512", "avx512vnni"};

uint64_t xgetbv0() {
  uint32_t eax = 0, edx = 0;
  __asm__ volatile("xgetbv" : "=a"(eax), "=d"(edx) : "c"(0));
  return (static_cast<uint64_t>(edx) << 32) | eax;
}

CpuInfo detect() {
  CpuInfo c;
  unsigned a = 0, b = 0, cx = 0, d = 0;
  if (!__get_cpuid(0, &a, &b, &cx, &d)) return c;
  const unsigned max_leaf = a;
  char vendor[13] = {};
  std::memcpy(vendor, &b, 4);
  std::memcpy(vendor + 4, &d, 4);
  std::memcpy(vendor + 8, &cx, 4);
  c.vendor = vendor;
  __get_cpuid(1, &a, &b, &cx, &d);
  const bool osxsave = (cx >> 27) & 1;
  c.fma = (cx >> 12) & 1;
  if (osxsave) {
    const uint64_t xcr0 = xgetbv0();
    c.os_saves_ymm = (xcr0 & 0x6) == 0x6;
    c.os_saves_zmm = (xcr0 & 0xe6) == 0xe6;
  }
  if (max_leaf >= 7) {
    __cpuid_count(7, 0, a, b, cx, d);
    c.avx2 = (b >> 5) & 1;
    c.avx512f = (b >> 16) & 1;
    c.avx512dq = (b >> 17) & 1;
    c.avx512bw = (b >> 30) & 1;
    c.avx512vl = (b >> 31) & 1;
    c.avx512vnni = (cx >> 11) & 1;
    __cpuid_count(7, 1, a, b, cx, d);
    c.avx512bf16 = (a >> 5) & 1;
  }
  char brand[49] = {};
  if (__get_cpuid(0x80000000, &a, &b, &cx, &d) && a >= 0x80000004) {
    for (unsigned i = 0; i < 3; ++i) {
      __get_cpuid(0x80000002 + i, &a, &b, &cx, &d);
      std::memcpy(brand + 16 * i, &a, 4);
      std::memcpy(brand + 16 * i + 4, &b, 4);
      std::memcpy(brand + 16 * i + 8, &cx, 4);
      std::memcpy(brand + 16 * i + 12, &d, 4);
    }
  }
  c.brand = brand;
  return c;
}

std::atomic<int> g_active{-1};
std::mutex g_init;

}  // namespace

std::string_view isa_name(Isa isa) { return kIsaNames[static_cast<int>(isa)]; }

const CpuInfo& cpu_info() {
  static const CpuInfo info = detect();
  return info;
}

bool isa_supported(Isa isa) {
  const CpuInfo& c = cpu_info();
  const bool avx2 = c.avx2 && c.fma && c.os_saves_ymm;
  const bool avx512 = avx2 && c.avx512f && c.avx512bw && c.avx512dq && c.avx512vl && c.os_saves_zmm;
  switch (isa) {
    case Isa::kScalar: return true;
    case Isa::kAvx2: return avx2;
    case Isa::kAvx512: return avx512;
    case Isa::kAvx512Vnni: return avx512 && c.avx512vnni;
  }
  return false;
}

std::vector<Isa> supported_isas() {
  std::vector<Isa> out;
  for (int i = 0; i < kIsaCount; ++i)
    if (isa_supported(static_cast<Isa>(i))) out.push_back(static_cast<Isa>(i));
  return out;
}

void set_active_isa(Isa isa) {
  if (!isa_supported(isa)) throw Error("ISA " + std::string(isa_name(isa)) + ": not supported by this CPU (" + cpu_info().brand + ")");
  g_active.store(static_cast<int>(isa));
}

Isa active_isa() {
  int v = g_active.load();
  if (v >= 0) return static_cast<Isa>(v);
  std::lock_guard lock(g_init);
  v = g_active.load();
  if (v >= 0) return static_cast<Isa>(v);
  if (const char* forced = std::getenv("TRAJROBUST_ISA"); forced != nullptr && *forced != '\0') {
    for (int i = 0; i < kIsaCount; ++i)
      if (kIsaNames[i] == forced) {
        set_active_isa(static_cast<Isa>(i));  // throws when the CPU cannot run it: never a silent fallback
        return static_cast<Isa>(i);
      }
    throw Error("TRAJROBUST_ISA=" + std::string(forced) + ": unknown (choose scalar, avx2, avx512 or avx512vnni)");
  }
  const auto all = supported_isas();
  g_active.store(static_cast<int>(all.back()));
  return all.back();
}

}  // namespace trajrobust::kernels
