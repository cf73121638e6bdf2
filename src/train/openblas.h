// Run-time controls of the OpenBLAS that libtorch's CPU matrix products go
// through (Debian's libtorch links libblas.so.3, OpenBLAS by default). Looked up
// with dlsym: another BLAS behind libblas.so.3 leaves both a no-op.
#pragma once

#include <string>

namespace trajrobust::openblas {

// "OpenBLAS 0.3.21, Haswell kernels", with "(pinned by OPENBLAS_CORETYPE=...)"
// where the environment chose them: OpenBLAS otherwise picks them for the CPU,
// and on an AVX-512 machine a pin to Haswell's AVX2 kernels makes the LSTM's
// training 1.5x slower (docs/benchmarks.md). "" without OpenBLAS.
std::string describe();

// OpenBLAS's own threads, one for the object's lifetime (when `single`): each
// data-parallel slice's products then run on the slice's thread instead of on a
// second pool that spins against it.
class SingleThreaded {
 public:
  explicit SingleThreaded(bool single);
  ~SingleThreaded();
  SingleThreaded(const SingleThreaded&) = delete;
  SingleThreaded& operator=(const SingleThreaded&) = delete;

 private:
  void (*set_)(int) = nullptr;
  int saved_ = 1;
};

}  // namespace trajrobust::openblas
