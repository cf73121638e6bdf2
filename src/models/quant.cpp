// Int8 quantisation: plan, observer, ranges, weights and the Dense layer (quant.h).
#include "src/models/quant.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>

#include "src/models/eigen_layers.h"
#include "trajrobust/error.h"

namespace trajrobust::quant {

namespace {
thread_local Observer* g_observer = nullptr;

std::vector<int64_t> shape_of(const TensorSpec& s) { return s.shape; }
}  // namespace

Observer* observer() { return g_observer; }
ScopedObserver::ScopedObserver(Observer* o) : previous_(g_observer) { g_observer = o; }
ScopedObserver::~ScopedObserver() { g_observer = previous_; }

bool is_int8(const TensorFile& f) {
  const auto it = f.metadata.find(kMetaPrecision);
  return it != f.metadata.end() && it->second == "int8";
}

QuantPlan plan_of(const TensorFile& f, const std::string& where) {
  const auto it = f.metadata.find(kMetaQuantization);
  if (it == f.metadata.end()) fail(where, "int8 weights without '" + std::string(kMetaQuantization) + "' metadata");
  QuantPlan plan;
  try {
    const auto j = nlohmann::json::parse(it->second);
    for (const auto& e : j.at("plan"))
      plan.push_back({e.at(0).get<std::string>(), e.at(1).get<std::string>(), e.size() > 2 ? e.at(2).get<std::string>() : std::string()});
  } catch (const std::exception& e) {
    fail(where, std::string("metadata 'quantization' is not a valid plan: ") + e.what());
  }
  return plan;
}

std::map<std::string, TensorSpec> quantized_specs(std::map<std::string, TensorSpec> specs, const QuantPlan& plan) {
  for (const auto& [weight, point, group] : plan) {
    if (!point.empty()) specs[range_name(point)] = {"F32", {2}};
    auto it = specs.find(weight);
    if (weight.empty() || it == specs.end()) continue;  // check_tensors reports a stray name's tensors as unexpected
    it->second.dtype = "I8";
    specs[scale_name(weight)] = {"F32", {shape_of(it->second).front()}};
  }
  return specs;
}

void check_weights(const TensorFile& f, const std::map<std::string, TensorSpec>& fp32_specs, const std::string& where) {
  check_tensors(f, is_int8(f) ? quantized_specs(fp32_specs, plan_of(f, where)) : fp32_specs, where);
}

Range read_range(const TensorFile& f, const std::string& point) {
  const float* r = f.tensors.at(range_name(point)).f32_data();
  if (!(std::isfinite(r[0]) && r[0] > 0.f && r[1] >= 0.f && r[1] <= kernels::kMaxActivation && r[1] == std::floor(r[1])))
    throw Error("activation range '" + range_name(point) + "' is not a positive scale and a zero point in [0, 127]");
  Range out{r[0], static_cast<int32_t>(r[1])};
  if (const auto it = f.metadata.find(kMetaQuantization); it != f.metadata.end()) {
    const auto j = nlohmann::json::parse(it->second, nullptr, /*allow_exceptions=*/false);
    if (j.is_object() && j.contains(kMetaDigitsKey)) {
      const auto& d = j[kMetaDigitsKey];
      if (!d.is_object()) throw Error("metadata 'quantization': '" + std::string(kMetaDigitsKey) + "' is not an object of points");
      if (const auto p = d.find(point); p != d.end()) {
        if (!p->is_number_integer() || (p->get<int>() != 1 && p->get<int>() != 2))
          throw Error("metadata 'quantization': point '" + point + "' has " + p->dump() + " digits, not 1 or 2");
        out.digits = p->get<int>();
      }
    }
  }
  return out;
}

std::vector<float> channel_scales(const float* w, int n, int k) {
  std::vector<float> s(static_cast<std::size_t>(n));
  for (int j = 0; j < n; ++j) {
    float m = 0.f;
    for (int t = 0; t < k; ++t) m = std::max(m, std::fabs(w[static_cast<std::size_t>(j) * k + t]));
    s[static_cast<std::size_t>(j)] = m > 0.f ? m / 127.f : 1.f;
  }
  return s;
}

Weights quantize_weights(const float* w, int n, int k) { return quantize_weights(w, n, k, channel_scales(w, n, k)); }

Weights quantize_weights(const float* w, int n, int k, const std::vector<float>& scales) {
  Weights q;
  q.n = n;
  q.k = k;
  q.q.resize(static_cast<std::size_t>(n) * k);
  q.scale = scales;
  for (int j = 0; j < n; ++j) {
    const float* row = w + static_cast<std::size_t>(j) * k;
    const float s = scales[static_cast<std::size_t>(j)];
    for (int t = 0; t < k; ++t)
      q.q[static_cast<std::size_t>(j) * k + t] = static_cast<int8_t>(std::clamp(std::nearbyint(row[t] / s), -127.f, 127.f));
  }
  return q;
}

Mat weights_fp32(const TensorFile& f, const std::string& weight) {
  if (f.tensors.at(weight).dtype != "I8") return layers::matrix(f, weight);
  const Weights q = read_weights(f, weight);
  Mat w(q.n, q.k);
  for (int j = 0; j < q.n; ++j)
    for (int t = 0; t < q.k; ++t) w(j, t) = q.scale[static_cast<std::size_t>(j)] * q.q[static_cast<std::size_t>(j) * q.k + t];
  return w;
}

Weights read_weights(const TensorFile& f, const std::string& weight) {
  const Tensor& t = f.tensors.at(weight);
  if (t.dtype != "I8") throw Error("internal: '" + weight + "' is not I8");
  if (t.shape.empty() || t.shape.front() <= 0) throw Error("weights '" + weight + "' have no rows");
  Weights q;
  q.n = static_cast<int>(t.shape.front());
  q.k = static_cast<int>(t.numel() / t.shape.front());
  q.q.resize(t.data.size());
  if (!t.data.empty()) std::memcpy(q.q.data(), t.data.data(), t.data.size());
  const float* s = f.tensors.at(scale_name(weight)).f32_data();
  q.scale.assign(s, s + q.n);
  for (float v : q.scale)
    if (!(std::isfinite(v) && v > 0.f)) throw Error("weight scales '" + scale_name(weight) + "' must be positive and finite");
  return q;
}

namespace {

float quantization_error(const std::vector<float>& v, Range r) {
  // Mean squared error of quantise-dequantise over (a stride of) the sample.
  const std::size_t step = std::max<std::size_t>(1, v.size() / 16384);
  double e = 0;
  std::size_t n = 0;
  const float inv = 1.f / r.scale;
  for (std::size_t i = 0; i < v.size(); i += step, ++n) {
    const float q = std::clamp(std::nearbyint(v[i] * inv) + static_cast<float>(r.zero), 0.f, static_cast<float>(kernels::kMaxActivation));
    const float d = v[i] - r.scale * (q - static_cast<float>(r.zero));
    e += static_cast<double>(d) * d;
  }
  return static_cast<float>(e / static_cast<double>(std::max<std::size_t>(n, 1)));
}

}  // namespace

namespace {
Range range_of_digits(std::vector<float> v, float observed_min, float observed_max, int digits);
}  // namespace

Range choose_range(std::vector<float> v, float observed_min, float observed_max, int digits) {
  Range r = range_of_digits(std::move(v), observed_min, observed_max, digits);
  r.digits = digits;
  return r;
}

namespace {
Range range_of_digits(std::vector<float> v, float observed_min, float observed_max, int digits) {
  if (digits == 2) {
    const float lo = std::min(observed_min, 0.f) * kHeadroom, hi = std::max(observed_max, 0.f) * kHeadroom;
    if (!(std::isfinite(lo) && std::isfinite(hi) && hi > lo)) return Range{};
    Range r;
    r.scale = (hi - lo) / static_cast<float>(kernels::kMaxActivation);
    r.zero = static_cast<int32_t>(std::clamp(std::nearbyint(-lo / r.scale), 0.f, static_cast<float>(kernels::kMaxActivation)));
    return r;
  }
  v.erase(std::remove_if(v.begin(), v.end(), [](float x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return Range{};
  std::sort(v.begin(), v.end());
  const bool non_negative = v.front() >= 0.f;
  const auto at = [&](double frac) { return v[static_cast<std::size_t>(std::llround(frac * static_cast<double>(v.size() - 1)))]; };
  Range best;
  float best_err = INFINITY;
  // Clip the tails at these fractions of the sample (0: the full range).
  for (double tail : {0.0, 1e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2}) {
    const float lo = non_negative ? 0.f : std::min(at(tail), 0.f), hi = std::max(at(1.0 - tail), 0.f);
    if (!(hi > lo)) continue;
    Range r;
    r.scale = (hi - lo) / static_cast<float>(kernels::kMaxActivation);
    r.zero = static_cast<int32_t>(std::clamp(std::nearbyint(-lo / r.scale), 0.f, static_cast<float>(kernels::kMaxActivation)));
    const float err = quantization_error(v, r);
    if (err < best_err) best_err = err, best = r;
  }
  return best;
}
}  // namespace

void quantize_rows(const float* x, int k, int rows, Range r, uint8_t* out, std::size_t stride) {
  const auto& kt = kernels::kernels();
  for (int i = 0; i < rows; ++i) {
    uint8_t* row = out + static_cast<std::size_t>(i) * stride;
    kt.quantize_u8(x + static_cast<std::size_t>(i) * k, row, static_cast<std::size_t>(k), 1.f / r.scale, r.zero);
    std::memset(row + k, 0, stride - static_cast<std::size_t>(k));
  }
}

Dense::Dense(const TensorFile& f, const std::string& weight, const std::string& bias, std::string point, QuantPlan* plan, int digits,
             const std::string& group)
    : point_(std::move(point)), digits_(digits) {
  const Tensor& t = f.tensors.at(weight);
  if (t.shape.empty() || t.shape.front() <= 0) throw Error("weights '" + weight + "' have no rows");
  n_ = static_cast<int>(t.shape.front());
  k_ = static_cast<int>(t.numel() / t.shape.front());
  has_bias_ = !bias.empty();
  if (has_bias_) b_ = layers::vector(f, bias);
  if (t.dtype == "I8") {
    if (point_.empty()) throw Error("internal: int8 weights '" + weight + "' on a raw-feature input");
    int8_ = true;
    const Weights q = read_weights(f, weight);
    in_ = read_range(f, point_);
    digits_ = in_.digits;
    packed_ = kernels::pack_s8(q.q.data(), n_, k_);
    scale_.resize(static_cast<std::size_t>(n_));
    for (int j = 0; j < n_; ++j) scale_[static_cast<std::size_t>(j)] = in_.scale * q.scale[static_cast<std::size_t>(j)];
    for (float v : scale_) scale_lo_.push_back(v / 127.f);
    return;
  }
  w_ = layers::matrix(f, weight);
  if (plan && !point_.empty()) plan->push_back({weight, point_, group});
}

Dense Dense::joint(const TensorFile& f, const std::vector<std::string>& weights, const Eigen::VectorXf& bias, const std::string& point) {
  Dense d;
  d.point_ = point;
  d.int8_ = true;
  d.in_ = read_range(f, point);
  d.digits_ = d.in_.digits;
  std::vector<Weights> parts;
  for (const auto& w : weights) parts.push_back(read_weights(f, w));
  d.n_ = parts.front().n;
  for (const auto& p : parts) {
    if (p.n != d.n_ || p.scale != parts.front().scale)
      throw Error("int8 weights '" + weights.front() + "' and '" + weights[&p - parts.data()] + "' do not share per-channel scales");
    d.k_ += p.k;
  }
  std::vector<int8_t> q(static_cast<std::size_t>(d.n_) * d.k_);
  for (int j = 0; j < d.n_; ++j) {
    int at = 0;
    for (const auto& p : parts)
      for (int t = 0; t < p.k; ++t, ++at) q[static_cast<std::size_t>(j) * d.k_ + at] = p.q[static_cast<std::size_t>(j) * p.k + t];
  }
  d.packed_ = kernels::pack_s8(q.data(), d.n_, d.k_);
  for (int j = 0; j < d.n_; ++j) {
    d.scale_.push_back(d.in_.scale * parts.front().scale[static_cast<std::size_t>(j)]);
    d.scale_lo_.push_back(d.scale_.back() / 127.f);
  }
  d.has_bias_ = true;
  d.b_ = bias;
  return d;
}

kernels::GemmA Dense::quantized_input(const Mat& x) const {
  thread_local AlignedVector<uint8_t> hi, lo;
  const std::size_t stride = static_cast<std::size_t>(packed_.k_pad);
  const int rows = static_cast<int>(x.cols());
  hi.assign(stride * static_cast<std::size_t>(rows), 0);
  if (digits_ == 1) {
    quantize_rows(x.data(), k_, rows, in_, hi.data(), stride);
    return kernels::GemmA{hi.data(), stride, rows};
  }
  lo.assign(hi.size(), 0);
  const auto& kt = kernels::kernels();
  for (int i = 0; i < rows; ++i)
    kt.quantize2_u8(x.data() + static_cast<std::size_t>(i) * k_, hi.data() + i * stride, lo.data() + i * stride,
                    static_cast<std::size_t>(k_), in_.scale, in_.zero);
  kernels::GemmA a{hi.data(), stride, rows};
  a.lo = lo.data();
  return a;
}

void Dense::requantise_into(kernels::GemmOut& o, uint8_t* hi, uint8_t* lo) const {
  o.kind = kernels::GemmOut::kU8;
  o.data = hi;
  o.out_scale = in_.scale;
  o.out_inv_scale = 1.f / in_.scale;
  o.out_zero = in_.zero;
  o.data_lo = digits_ == 2 ? lo : nullptr;
  o.out_inv_lo = static_cast<float>(kernels::kMaxActivation) / in_.scale;
}

void Dense::gemm(const kernels::GemmA& a, kernels::GemmOut out) const {
  out.scale = scale_.data();
  out.scale_lo = scale_lo_.data();
  out.bias = has_bias_ ? b_.data() : nullptr;
  out.a_zero = in_.zero;
  kernels::kernels().gemm_u8s8(a, packed_, out);
}

void Dense::apply(const Mat& x, Mat& y, bool relu, bool accumulate) const {
  if (x.rows() != k_) throw Error("internal: layer input has " + std::to_string(x.rows()) + " rows, expected " + std::to_string(k_));
  if (!int8_) {
    if (!point_.empty()) {
      observe(point_, x.data(), static_cast<std::size_t>(x.size()));
      count_work(point_, static_cast<uint64_t>(x.cols()) * static_cast<uint64_t>(k_) * static_cast<uint64_t>(n_));
    }
    if (accumulate) {
      y.noalias() += w_ * x;
      if (has_bias_) y.colwise() += b_;
    } else {
      y.noalias() = w_ * x;
      if (has_bias_) y.colwise() += b_;
    }
    if (relu) y = y.cwiseMax(0.f);
    return;
  }
  const int rows = static_cast<int>(x.cols());
  if (!accumulate) y.resize(n_, rows);
  kernels::GemmOut o;
  o.kind = kernels::GemmOut::kF32;
  o.data = y.data();
  o.map = kernels::RowMap::dense(static_cast<std::size_t>(n_));
  o.accumulate = accumulate;
  o.relu = relu;
  gemm(quantized_input(x), o);
}

}  // namespace trajrobust::quant
