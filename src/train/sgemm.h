// Single-precision matrix products on oneDNN's sgemm, on the calling thread:
// the LSTM's hand-written encoder and decoder, forward and backward, and
// MultiPath++'s Linear layers (LinearFn), all in torch_models.cpp.
// oneDNN picks its kernels from the CPU's features; libtorch's own products go
// through OpenBLAS, whose kernels an environment can pin to an older ISA
// (OPENBLAS_CORETYPE=Haswell on the Zen 5: 98 GFLOP/s against oneDNN's 195 on
// the decoder's shapes, one core; docs/benchmarks.md).
#pragma once

#include <torch/torch.h>

namespace trajrobust::torchm {

// c = op(a) op(b), plus c's old values when `accumulate`. All three are 2-D CPU
// float tensors whose rows are contiguous (column stride 1; views are fine).
// One thread: its callers run inside a data-parallel slice, one per core, or
// inside a sweep's worker. Throws Error on mismatched shapes.
void sgemm(const torch::Tensor& a, bool trans_a, const torch::Tensor& b, bool trans_b, const torch::Tensor& c, bool accumulate);

}  // namespace trajrobust::torchm
