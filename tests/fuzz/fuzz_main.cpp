// libFuzzer's entry for every target of targets.h, one binary: the target is
// named by TRAJROBUST_FUZZ_TARGET in the environment; `trajrobust_fuzz
// -list_targets=1` prints each target and its dictionary. tools/fuzz.sh runs them all.
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "tests/fuzz/targets.h"

namespace {
const trajrobust::fuzz::Target* g_target = nullptr;
}

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  for (int i = 1; i < *argc; ++i)
    if (std::strcmp((*argv)[i], "-list_targets=1") == 0) {
      for (const auto& t : trajrobust::fuzz::targets())
        std::printf("%.*s %.*s\n", static_cast<int>(t.name.size()), t.name.data(), static_cast<int>(t.dict.size()), t.dict.data());
      std::exit(0);
    }
  const char* name = std::getenv("TRAJROBUST_FUZZ_TARGET");
  g_target = name ? trajrobust::fuzz::find_target(name) : nullptr;
  if (!g_target) {
    std::fprintf(stderr, "trajrobust_fuzz: set TRAJROBUST_FUZZ_TARGET to one of:");
    for (const auto& t : trajrobust::fuzz::targets()) std::fprintf(stderr, " %.*s", static_cast<int>(t.name.size()), t.name.data());
    std::fprintf(stderr, "\n");
    std::exit(2);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) { return g_target->run(data, size); }
