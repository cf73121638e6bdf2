// Internal to src/models: int8 quantisation. The plan (which weight matrices
// are int8 and which activation point feeds each), the calibration observer,
// activation ranges, per-channel weight quantisation, and `Dense`, the matrix
// layer every learned model uses in both precisions (docs/quantization.md).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "kernels/kernels.h"
#include "trajrobust/predictor.h"
#include "trajrobust/safetensors.h"

namespace trajrobust::quant {

using Mat = Eigen::MatrixXf;

inline constexpr const char* kMetaPrecision = "precision";        // "int8" in quantised files
inline constexpr const char* kMetaQuantization = "quantization";  // JSON: plan, method, calibration data

// An activation's code: x ~ scale (hi - zero) + scale / 127 (lo - kLowZero),
// two u7 digits (14 bits); with one digit, x ~ scale (hi - zero). One digit
// loses 2-90% minADE on these models (docs/quantization.md); two keep it within 1%.
inline constexpr int kActivationDigits = 2;  // a point's digits unless its file says one
struct Range {
  float scale = 1.f;
  int32_t zero = 0;
  int digits = kActivationDigits;
};
// The quantization metadata's "digits": {point: 1, ...} lists the one-digit
// points; every other point has two (files without the key: all two).
inline constexpr const char* kMetaDigitsKey = "digits";

// Tensor names in a quantised file: the int8 weight keeps its name (dtype I8)
// and gains per-output-channel scales; each activation point gets its range.
inline std::string scale_name(const std::string& weight) { return weight + "_scale"; }
inline std::string range_name(const std::string& point) { return point + ".input_range"; }

// Calibration: a thread-local observer sees every named activation point the
// fp32 engine computes (null outside `trajrobust quantize`).
class Observer {
 public:
  virtual ~Observer() = default;
  virtual void see(const std::string& point, const float* x, std::size_t n) = 0;
  // The multiply-accumulates a layer did on point's values (what one digit there would halve).
  virtual void work(const std::string& point, uint64_t macs) {
    (void)point;
    (void)macs;
  }
};
Observer* observer();
class ScopedObserver {
 public:
  explicit ScopedObserver(Observer* o);
  ~ScopedObserver();
  ScopedObserver(const ScopedObserver&) = delete;
  ScopedObserver& operator=(const ScopedObserver&) = delete;

 private:
  Observer* previous_;
};
inline void observe(const std::string& point, const float* x, std::size_t n) {
  if (Observer* o = observer()) o->see(point, x, n);
}
inline void count_work(const std::string& point, uint64_t macs) {
  if (Observer* o = observer()) o->work(point, macs);
}

// A quantised file: metadata precision == "int8" and its plan.
bool is_int8(const TensorFile& f);
QuantPlan plan_of(const TensorFile& f, const std::string& where);
// An fp32 model's tensor list as its quantised file holds it.
std::map<std::string, TensorSpec> quantized_specs(std::map<std::string, TensorSpec> specs, const QuantPlan& plan);
// A point's range and digits; throws Error for a range or digit count out of bounds.
Range read_range(const TensorFile& f, const std::string& point);
// check_tensors against an fp32 model's tensor list, rewritten by the plan for an int8 file.
void check_weights(const TensorFile& f, const std::map<std::string, TensorSpec>& fp32_specs, const std::string& where);

// Per-output-channel symmetric int8: w[j][t] ~ scale[j] * q[j][t], |q| <= 127.
struct Weights {
  int n = 0, k = 0;
  std::vector<int8_t> q;
  std::vector<float> scale;
};
Weights quantize_weights(const float* w, int n, int k);
Weights quantize_weights(const float* w, int n, int k, const std::vector<float>& scales);
std::vector<float> channel_scales(const float* w, int n, int k);  // max |w[j][.]| / 127
Weights read_weights(const TensorFile& f, const std::string& weight);  // an I8 tensor [n, ...] and its scales
// A weight matrix [n, k] in fp32 whatever its dtype (I8: dequantised).
Mat weights_fp32(const TensorFile& f, const std::string& weight);

// The calibration method (docs/quantization.md). Two digits: the whole
// observed range [min, max] (including 0) widened kHeadroom times, since at
// 14 bits clipping costs far more than resolution. One digit: the range of
// least squared quantisation error on the sample, among tail clips.
inline constexpr float kHeadroom = 2.f;
Range choose_range(std::vector<float> sample, float observed_min, float observed_max, int digits = kActivationDigits);

// Quantises a float matrix (Eigen column-major [k, cols]: column = row of the
// GEMM) into u8 rows of `stride` bytes (stride >= k, padding zero).
void quantize_rows(const float* x, int k, int rows, Range r, uint8_t* out, std::size_t stride);

// y = W x (+ b) over a set of columns: fp32 (Eigen) or int8 (gemm_u8s8, input
// quantised with the calibrated range, per-channel scales and bias fused).
class Dense {
 public:
  Dense() = default;
  // `point` empty: the input is raw features, kept fp32 and never observed.
  // Otherwise an fp32 file adds {weight, point} to `plan` (if given) and
  // observes the input during calibration; an int8 file loads it as int8.
  Dense(const TensorFile& f, const std::string& weight, const std::string& bias, std::string point, QuantPlan* plan,
        int digits = kActivationDigits, const std::string& group = "");
  // int8 only: int8 weights of one scale group side by side ([W_a | W_b], inputs
  // concatenated in the same order), one input range, an fp32 bias.
  static Dense joint(const TensorFile& f, const std::vector<std::string>& weights, const Eigen::VectorXf& bias, const std::string& point);
  int outputs() const { return n_; }
  int inputs() const { return k_; }
  bool int8() const { return int8_; }
  Range input_range() const { return in_; }
  // y = W x + b (relu: max(., 0)); accumulate: y += W x + b.
  void apply(const Mat& x, Mat& y, bool relu = false, bool accumulate = false) const;
  Mat operator()(const Mat& x, bool relu = false) const {
    Mat y;
    apply(x, y, relu);
    return y;
  }
  int digits() const { return digits_; }
  // int8 only: from u8 rows (GemmA), into `out` (the caller sets kind and map).
  void gemm(const kernels::GemmA& a, kernels::GemmOut out) const;
  // int8 only: quantises x with this layer's input range (and digits) into thread-local buffers.
  kernels::GemmA quantized_input(const Mat& x) const;
  // The output side of a GemmOut that requantises into this layer's input code.
  void requantise_into(kernels::GemmOut& o, uint8_t* hi, uint8_t* lo) const;

 private:
  int n_ = 0, k_ = 0;
  bool int8_ = false;
  std::string point_;
  Mat w_;  // fp32 only
  Eigen::VectorXf b_;
  bool has_bias_ = false;
  kernels::PackedS8 packed_;  // int8
  std::vector<float> scale_, scale_lo_;  // in.scale * weight scale[j]; / 127 for the low digit
  int digits_ = kActivationDigits;
  Range in_;
};

}  // namespace trajrobust::quant
