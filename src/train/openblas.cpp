#include "src/train/openblas.h"

#include <dlfcn.h>

#include <cstdlib>

namespace trajrobust::openblas {

namespace {

template <class F>
F symbol(const char* name) {
  return reinterpret_cast<F>(dlsym(RTLD_DEFAULT, name));
}

}  // namespace

std::string describe() {
  const auto core = symbol<char* (*)()>("openblas_get_corename");
  const auto config = symbol<char* (*)()>("openblas_get_config");  // "OpenBLAS 0.3.21 NO_LAPACKE DYNAMIC_ARCH ..."
  if (!core || !config) return "";
  std::string version = config();
  const auto second = version.find(' ', version.find(' ') + 1);
  if (second != std::string::npos) version.resize(second);
  std::string d = version + ", " + core() + " kernels";
  const char* pinned = std::getenv("OPENBLAS_CORETYPE");
  if (pinned && *pinned) d += std::string(" (pinned by OPENBLAS_CORETYPE=") + pinned + ")";
  return d;
}

SingleThreaded::SingleThreaded(bool single) {
  if (!single) return;
  set_ = symbol<void (*)(int)>("openblas_set_num_threads");
  const auto get = symbol<int (*)()>("openblas_get_num_threads");
  if (!set_ || !get) {
    set_ = nullptr;
    return;
  }
  saved_ = get();
  set_(1);
}

SingleThreaded::~SingleThreaded() {
  if (set_) set_(saved_);
}

}  // namespace trajrobust::openblas
