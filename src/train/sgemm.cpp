#include "src/train/sgemm.h"

#include <oneapi/dnnl/dnnl.h>
#include <omp.h>

#include <string>

#include "trajrobust/error.h"

namespace trajrobust::torchm {

namespace {

void check_operand(const torch::Tensor& t, const char* name) {
  if (t.dim() != 2 || t.scalar_type() != torch::kFloat32 || !t.device().is_cpu() || t.stride(1) != 1 || t.stride(0) < t.size(1))
    throw Error(std::string("sgemm: ") + name + " is not a 2-D CPU float matrix with contiguous rows");
}

// oneDNN threads its sgemm with omp_get_max_threads() of the calling thread;
// this thread's value is 1 for the guard's lifetime.
class OneOmpThread {
 public:
  OneOmpThread() : saved_(omp_get_max_threads()) {
    if (saved_ != 1) omp_set_num_threads(1);
  }
  ~OneOmpThread() {
    if (saved_ != 1) omp_set_num_threads(saved_);
  }
  OneOmpThread(const OneOmpThread&) = delete;
  OneOmpThread& operator=(const OneOmpThread&) = delete;

 private:
  int saved_;
};

}  // namespace

void sgemm(const torch::Tensor& a, bool trans_a, const torch::Tensor& b, bool trans_b, const torch::Tensor& c, bool accumulate) {
  check_operand(a, "a");
  check_operand(b, "b");
  check_operand(c, "c");
  const int64_t m = c.size(0), n = c.size(1), k = trans_a ? a.size(0) : a.size(1);
  if ((trans_a ? a.size(1) : a.size(0)) != m || (trans_b ? b.size(1) : b.size(0)) != k || (trans_b ? b.size(0) : b.size(1)) != n)
    throw Error("sgemm: the shapes do not chain: [" + std::to_string(a.size(0)) + ", " + std::to_string(a.size(1)) + "] x [" +
                std::to_string(b.size(0)) + ", " + std::to_string(b.size(1)) + "] into [" + std::to_string(m) + ", " +
                std::to_string(n) + "]");
  if (m == 0 || n == 0) return;
  if (k == 0) {
    if (!accumulate) c.zero_();
    return;
  }
  const OneOmpThread one;
  const dnnl_status_t st = dnnl_sgemm(trans_a ? 'T' : 'N', trans_b ? 'T' : 'N', m, n, k, 1.f, a.data_ptr<float>(), a.stride(0),
                                      b.data_ptr<float>(), b.stride(0), accumulate ? 1.f : 0.f, c.data_ptr<float>(), c.stride(0));
  if (st != dnnl_success) throw Error("sgemm: oneDNN's dnnl_sgemm failed with status " + std::to_string(static_cast<int>(st)));
}

}  // namespace trajrobust::torchm
