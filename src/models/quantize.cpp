// Post-training quantisation (trajrobust/quantize.h): calibration observer,
// range choice, weight quantisation, the int8 file.
#include "trajrobust/quantize.h"

#include <chrono>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <tbb/parallel_for.h>

#include "trajrobust/metrics.h"

#include "src/models/model_loading.h"
#include "src/models/quant.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/model_input.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

constexpr std::size_t kReservoir = 1 << 16;  // samples kept per point
constexpr std::size_t kPerCall = 4096;       // at most this many values taken from one observation

// Keeps every point's observed minimum and maximum (what the two-digit method
// uses) and, for the points given one digit only, a uniform sample: each
// observation offers an evenly spaced subset, a reservoir keeps kReservoir.
class Calibrator final : public quant::Observer {
 public:
  // `sample_all`: every point keeps a sample (the digit search may give any one digit).
  Calibrator(std::set<std::string> sampled, bool sample_all) : sampled_(std::move(sampled)), sample_all_(sample_all) {}
  void work(const std::string& point, uint64_t macs) override { at(point).macs += macs; }
  void see(const std::string& point, const float* x, std::size_t n) override {
    Point& p = at(point);
    if (n == 0) return;
    for (std::size_t i = 0; i < n; ++i)
      if (std::isfinite(x[i])) p.min = std::min(p.min, x[i]), p.max = std::max(p.max, x[i]);
    ++p.calls;
    if (!sample_all_ && !sampled_.count(point)) return;
    const std::size_t step = (n + kPerCall - 1) / kPerCall;
    for (std::size_t i = p.rng() % step; i < n; i += step) {
      ++p.offered;
      if (p.sample.size() < kReservoir) {
        p.sample.push_back(x[i]);
      } else {
        const uint64_t j = p.rng() % p.offered;
        if (j < kReservoir) p.sample[j] = x[i];
      }
    }
  }
  struct Point {
    std::vector<float> sample;
    uint64_t offered = 0, calls = 0, macs = 0;
    float min = INFINITY, max = -INFINITY;  // over every value seen
    std::mt19937_64 rng;
  };
  std::map<std::string, Point> points_;

 private:
  Point& at(const std::string& point) {
    auto [it, fresh] = points_.try_emplace(point);
    if (fresh) it->second.rng.seed(std::hash<std::string>{}(point) ^ 0x9E3779B97F4A7C15ull);
    return it->second;
  }
  std::set<std::string> sampled_;
  bool sample_all_ = false;
};

Tensor i8_tensor(std::vector<int64_t> shape, const std::vector<int8_t>& v) {
  Tensor t;
  t.dtype = "I8";
  t.shape = std::move(shape);
  t.data.resize(v.size());
  std::memcpy(t.data.data(), v.data(), v.size());
  return t;
}

}  // namespace

std::vector<Perturbation> default_calibration_perturbations() {
  return parse_perturbation_list(study_perturbation_list(), "--perturbations");
}

QuantizeResult quantize_model(const QuantizeConfig& cfg) {
  const auto start = std::chrono::steady_clock::now();
  if (!is_learned(cfg.model)) throw Error("--model: '" + cfg.model + "' has no weights to quantise");
  if (cfg.data.empty()) throw Error("--data: no calibration shards");
  if (cfg.agents == 0) throw Error("--agents: must be at least 1");
  const TensorFile f = read_safetensors(cfg.weights);
  if (const auto it = f.metadata.find(kMetaModel); it == f.metadata.end() || it->second != cfg.model)
    fail(cfg.weights, "holds weights of model '" + (it == f.metadata.end() ? std::string("?") : it->second) + "', not '" + cfg.model + "'");
  if (quant::is_int8(f)) fail(cfg.weights, "is already int8; quantise the fp32 weights");
  ModelOptions options;
  const std::unique_ptr<Predictor> model = make_engine_predictor(cfg.model, f, cfg.weights, options);
  const QuantPlan plan = model->quant_plan();
  if (plan.empty()) throw Error("internal: model '" + cfg.model + "' has no quantisation plan");

  const std::set<std::string> one_digit(cfg.one_digit.begin(), cfg.one_digit.end());
  {
    std::set<std::string> points;
    for (const auto& q : plan)
      if (!q.point.empty()) points.insert(q.point);
    for (const auto& p : one_digit)
      if (!points.count(p)) {
        std::string all;
        for (const auto& q : points) all += (all.empty() ? "" : ", ") + q;
        throw Error("--one-digit: '" + p + "' is not an activation point of " + cfg.model + " (its points: " + all + ")");
      }
  }
  // Calibration: the fp32 engine on the first `agents` targets, under every perturbation.
  Calibrator cal(one_digit, cfg.digit_budget > 0);
  uint64_t agents = 0;
  {
    const quant::ScopedObserver scope(&cal);
    BatchReader reader(cfg.data, kDefaultBatchSize, Verify::kFull);
    AgentBatch batch(kDefaultBatchSize);
    ModelInput input(kDefaultBatchSize);
    while (agents < cfg.agents && reader.next(batch)) {
      for (const Perturbation& p : cfg.perturbations) {
        build_model_input(batch, p, cfg.seed, input);
        Prediction pred(batch.capacity(), model->modes());
        model->predict(input, pred);
      }
      agents += static_cast<uint64_t>(batch.size());
    }
  }
  if (agents == 0) throw Error(cfg.data.front() + ": the calibration data has no tracks to predict");

  // Scale groups: every member quantised with the largest per-channel scale of the group.
  std::map<std::string, std::vector<float>> group_scales;
  for (const auto& [weight, point, group] : plan) {
    if (group.empty() || weight.empty()) continue;
    const Tensor& t = f.tensors.at(weight);
    const int n = static_cast<int>(t.shape.front()), k = static_cast<int>(t.numel() / t.shape.front());
    const std::vector<float> s = quant::channel_scales(t.f32_data(), n, k);
    auto [it, fresh] = group_scales.try_emplace(group, s);
    if (!fresh) {
      if (it->second.size() != s.size()) throw Error("internal: scale group '" + group + "' mixes channel counts");
      for (std::size_t j = 0; j < s.size(); ++j) it->second[j] = std::max(it->second[j], s[j]);
    }
  }
  nlohmann::json calibration = {{"fp32_weights", cfg.weights},
                                {"data", cfg.data_label},
                                {"agents", agents},
                                {"perturbations",
                                 [&] {
                                   nlohmann::json a = nlohmann::json::array();
                                   for (const auto& p : cfg.perturbations) a.push_back(p.label);
                                   return a;
                                 }()},
                                {"seed", cfg.seed}};
  QuantizeResult r;
  // The int8 file with `one` as the one-digit points: the plan's weights as I8
  // with per-channel scales, every point's range.
  const auto build = [&](const std::set<std::string>& one) {
    TensorFile out = f;
    r.weights = r.points = 0;
    nlohmann::json plan_json = nlohmann::json::array(), ranges = nlohmann::json::object(), digits_json = nlohmann::json::object();
    for (const auto& [weight, point, group] : plan) {
      plan_json.push_back(group.empty() ? nlohmann::json{weight, point} : nlohmann::json{weight, point, group});
      if (!point.empty() && !out.tensors.count(quant::range_name(point))) {
        const auto it = cal.points_.find(point);
        if (it == cal.points_.end() || it->second.calls == 0)
          throw Error("calibration never reached activation point '" + point + "' of " + cfg.model);
        const int digits = one.count(point) ? 1 : 2;
        const quant::Range range = quant::choose_range(it->second.sample, it->second.min, it->second.max, digits);
        if (digits == 1) digits_json[point] = 1;
        out.tensors[quant::range_name(point)] = Tensor::f32({2}, {range.scale, static_cast<float>(range.zero)});
        ranges[point] = {range.scale, range.zero};
        ++r.points;
      }
      if (weight.empty()) continue;
      Tensor& t = out.tensors.at(weight);
      const int n = static_cast<int>(t.shape.front()), k = static_cast<int>(t.numel() / t.shape.front());
      const quant::Weights q = group.empty() ? quant::quantize_weights(t.f32_data(), n, k)
                                             : quant::quantize_weights(t.f32_data(), n, k, group_scales.at(group));
      out.tensors[quant::scale_name(weight)] = Tensor::f32({n}, q.scale);
      t = i8_tensor(t.shape, q.q);
      ++r.weights;
    }
    out.metadata[quant::kMetaPrecision] = "int8";
    nlohmann::json quantization =
        nlohmann::json{{"plan", plan_json},
                       {"method", "per-output-channel symmetric s8 weights (max |w| / 127; a scale group shares the largest); "
                                  "per-tensor activations as two u7 digits (14 bits), range [min, max] of every calibration "
                                  "value (with 0) widened 2x"},
                       {"calibration", calibration},
                       {"ranges", ranges}};
    if (!digits_json.empty()) {  // absent: every point two digits, as files before per-point digits
      quantization[quant::kMetaDigitsKey] = digits_json;
      quantization["method"] = quantization["method"].get<std::string>() +
                               "; the points under 'digits' are one u7 digit, range of least squared error among tail clips";
    }
    out.metadata[quant::kMetaQuantization] = quantization.dump();
    return out;
  };

  std::set<std::string> chosen = one_digit;
  if (cfg.digit_budget > 0) {
    // The digit search (docs/quantization.md): the points in descending order of
    // the MACs that read them; each goes to one digit if the int8 model's minADE
    // on the search targets stays within the budget of the fp32 model's under
    // every calibration perturbation.
    if (cfg.search_data.empty()) throw Error("--digit-budget: needs --search-data (held-out shards, e.g. the validation split)");
    std::vector<AgentBatch> batches;
    {
      BatchReader reader(cfg.search_data, kDefaultBatchSize, Verify::kFull);
      uint64_t n = 0;
      while (n < cfg.search_agents) {
        AgentBatch b(kDefaultBatchSize);
        if (!reader.next(b)) break;
        n += static_cast<uint64_t>(b.size());
        batches.push_back(std::move(b));
      }
      if (n == 0) throw Error(cfg.search_data.front() + ": the search data has no tracks to predict");
    }
    // Mean minADE of the scored targets per perturbation; batches in parallel, summed in order.
    const auto min_ade = [&](const Predictor& p) {
      std::vector<double> sums(batches.size() * cfg.perturbations.size(), 0.0);
      std::vector<std::size_t> counts(sums.size(), 0);
      tbb::parallel_for(std::size_t{0}, sums.size(), [&](std::size_t i) {
        const AgentBatch& b = batches[i / cfg.perturbations.size()];
        ModelInput in(b.capacity());
        build_model_input(b, cfg.perturbations[i % cfg.perturbations.size()], cfg.seed, in);
        Prediction pred(b.capacity(), p.modes());
        p.predict(in, pred);
        pred.to_world(in);
        std::vector<TrajectoryMetrics> m(static_cast<std::size_t>(b.capacity()));
        compute_metrics(b, in, pred, MetricCompat::kStandard, m.data());
        for (int s = 0; s < b.size(); ++s)
          if (m[static_cast<std::size_t>(s)].scored) sums[i] += m[static_cast<std::size_t>(s)].min_ade, ++counts[i];
      });
      std::vector<double> out(cfg.perturbations.size(), 0.0);
      std::vector<std::size_t> n(cfg.perturbations.size(), 0);
      for (std::size_t i = 0; i < sums.size(); ++i) out[i % out.size()] += sums[i], n[i % out.size()] += counts[i];
      for (std::size_t k = 0; k < out.size(); ++k) out[k] /= static_cast<double>(std::max<std::size_t>(n[k], 1));
      return out;
    };
    const std::vector<double> reference = min_ade(*model);
    const auto error = [&](const std::set<std::string>& one) {
      const TensorFile file = build(one);
      const auto q = make_engine_predictor(cfg.model, file, cfg.out, options);
      const std::vector<double> got = min_ade(*q);
      double worst = 0;
      for (std::size_t k = 0; k < got.size(); ++k) worst = std::max(worst, std::fabs(got[k] - reference[k]) / reference[k]);
      return worst;
    };
    std::vector<std::pair<uint64_t, std::string>> order;
    for (const auto& [point, p] : cal.points_)
      if (p.macs > 0 && !chosen.count(point)) order.emplace_back(p.macs, point);
    std::sort(order.begin(), order.end(), [](const auto& x, const auto& y) { return x.first != y.first ? x.first > y.first : x.second < y.second; });
    nlohmann::json trials = nlohmann::json::array();
    r.search_error = error(chosen);
    for (const auto& [macs, point] : order) {
      std::set<std::string> trial = chosen;
      trial.insert(point);
      const double e = error(trial);
      const bool keep = e <= cfg.digit_budget;
      if (keep) chosen = std::move(trial), r.search_error = e;
      trials.push_back({{"point", point}, {"macs", macs}, {"error", e}, {"one_digit", keep}});
      r.trials.push_back({point, macs, e, keep});
    }
    calibration["digit_search"] = {{"budget", cfg.digit_budget},
                                   {"data", cfg.search_label},
                                   {"agents", cfg.search_agents},
                                   {"error", r.search_error},
                                   {"trials", trials}};
  }
  TensorFile out = build(chosen);
  r.one_digit.assign(chosen.begin(), chosen.end());
  // Loads as int8 before it is written: a plan the engine cannot run never lands.
  make_engine_predictor(cfg.model, out, cfg.out, options);
  write_safetensors(cfg.out, out);
  r.agents = agents;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace trajrobust
