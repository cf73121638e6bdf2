// MultiPath++ on the engine's own code: sets are matrices with one column per
// element; int8 runs a batch's targets side by side through each layer, fp32
// (Eigen) one target at a time.
#include <cmath>

#include "src/models/eigen_layers.h"
#include "src/models/model_loading.h"
#include "src/models/quant.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/predictor.h"

namespace trajrobust {

namespace {

using layers::Linear;
using layers::Mat;
using layers::Mlp;
using layers::Vec;


// Multi-context gating over the sets of several targets side by side: target
// j's elements are columns [first[j], first[j + 1]) of `set` and its context
// is column j of `context`. Every layer is one GEMM over all the targets'
// columns; the gating and the pooling run per target.
struct Mcg {
  std::vector<Mlp> set_mlp, ctx_mlp;
  Mcg() = default;
  Mcg(const TensorFile& f, const std::string& p, int blocks, QuantPlan* plan) {
    for (int k = 0; k < blocks; ++k) {
      set_mlp.emplace_back(f, p + ".s" + std::to_string(k), plan);
      ctx_mlp.emplace_back(f, p + ".c" + std::to_string(k), plan);
    }
  }
  // `valid[i]` 0: element i is kept at zero and left out of the max.
  void apply(Mat& set, const std::vector<int>& first, const std::vector<uint8_t>& valid, Mat& context) const {
    const auto& k = kernels::kernels();
    const int d = static_cast<int>(set.rows());
    for (std::size_t b = 0; b < set_mlp.size(); ++b) {
      if (set.cols() == 0) return;  // no target has an element: every context stays
      Mat gated = set_mlp[b](set);
      const Mat g = ctx_mlp[b](context);
      for (Eigen::Index j = 0; j < context.cols(); ++j) {
        const std::size_t o = static_cast<std::size_t>(first[static_cast<std::size_t>(j)]);
        k.mcg_combine(set.data() + o * d, gated.data() + o * d, g.col(j).data(), d, first[static_cast<std::size_t>(j) + 1] - static_cast<int>(o),
                      valid.data() + o, context.col(j).data());
      }
    }
  }
};

// Column offsets of sets of equal size n for `targets` targets.
std::vector<int> equal_sets(int targets, int n) {
  std::vector<int> first(static_cast<std::size_t>(targets) + 1);
  for (int j = 0; j <= targets; ++j) first[static_cast<std::size_t>(j)] = j * n;
  return first;
}

class EngineMultipath final : public Predictor {
 public:
  EngineMultipath(const TensorFile& f, const MultipathConfig& c, std::string name, const std::string& where)
      : c_(c), name_(std::move(name)) {
    quant::check_weights(f, multipath_tensor_specs(c), where);
    QuantPlan* plan = &plan_;
    state_ = layers::load_lstm(f, "state_lstm", 1, plan);
    diff_ = layers::load_lstm(f, "diff_lstm", 1, plan);
    step_proj_ = Linear(f, "step_proj", plan, true);
    agent_proj_ = Linear(f, "agent_proj", plan, true);
    road_proj_ = Linear(f, "road_proj", plan, true);
    step_mcg_ = Mcg(f, "step_mcg", c.mcg_blocks, plan);
    agent_mcg_ = Mcg(f, "agent_mcg", c.mcg_blocks, plan);
    road_mcg_ = Mcg(f, "road_mcg", c.mcg_blocks, plan);
    target_mlp_ = Mlp(f, "target_mlp", plan);
    context_mlp_ = Mlp(f, "context_mlp", plan);
    for (int d = 0; d < c.decoders; ++d) {
      anchors_.push_back(layers::matrix(f, "anchors" + std::to_string(d)).transpose());  // [D, M]
      decoder_mcg_.emplace_back(f, "decoder_mcg" + std::to_string(d), c.mcg_blocks, plan);
    }
    if (c.decoders > 1) {
      // Keys and values through one projection (rows D .. 3D of in_proj); the
      // queries are learned constants, so their projection is done here, in fp32.
      in_proj_ = quant::Dense(f, "attention.in_proj_weight", "attention.in_proj_bias", "attention.in_proj", plan);
      const Mat queries = layers::matrix(f, "queries").transpose();
      const Vec b = layers::vector(f, "attention.in_proj_bias");
      const int D = c.hidden;
      q_ = quant::weights_fp32(f, "attention.in_proj_weight").topRows(D) * queries;
      q_.colwise() += b.head(D);
      out_proj_ = Linear(f, "attention.out_proj", plan);
    }
    head_ = Mlp(f, "head", plan);
  }
  QuantPlan quant_plan() const override { return plan_; }
  std::string_view name() const override { return name_; }
  uint32_t uses() const override { return learned_model_uses(name_); }
  int modes() const override { return c_.modes; }

  // Every observed target of the batch goes through each layer together (int8:
  // one GEMM per layer over all their columns, exact per column). The fp32
  // engine keeps one target at a time, so its bytes, and the calibration that
  // observes it, do not depend on how targets are batched.
  void predict(const ModelInput& in, Prediction& out) const override {
    thread_local SceneContext ctx;
    thread_local std::vector<MultipathInputs> xs;
    std::vector<int> slots;
    for (int s = 0; s < in.batch->size(); ++s)
      if (in.observed(s)) slots.push_back(s);
    if (xs.size() < slots.size()) xs.resize(slots.size());
    for (std::size_t j = 0; j < slots.size(); ++j) multipath_features(in, slots[j], c_, ctx, xs[j]);
    const std::size_t step = head_.l1.d.int8() ? std::max<std::size_t>(slots.size(), 1) : std::size_t{1};
    for (std::size_t j = 0; j < slots.size(); j += step)
      forward(xs.data() + j, slots.data() + j, static_cast<int>(std::min(step, slots.size() - j)), out);
  }

  void forward(const MultipathInputs* x, const int* slots, int B, Prediction& out) const {
    const int D = c_.hidden, M = c_.modes;
    const auto ub = static_cast<std::size_t>(B);
    // Target histories: the two LSTMs step over all targets, then gating over the steps.
    std::vector<Mat> hs(1, Mat::Zero(D, B)), cs(1, Mat::Zero(D, B)), hd(1, Mat::Zero(D, B)), cd(1, Mat::Zero(D, B));
    Mat steps(kMpTargetFeatures, kHistorySteps * B), state_in(kMpStateFeatures, B), diff_in(5, B);
    std::vector<uint8_t> step_valid(static_cast<std::size_t>(kHistorySteps) * ub);
    for (int t = 0; t < kHistorySteps; ++t) {
      for (int j = 0; j < B; ++j) {
        const Eigen::Map<const Vec> f(&x[j].target[static_cast<std::size_t>(t) * kMpTargetFeatures], kMpTargetFeatures);
        steps.col(j * kHistorySteps + t) = f;
        step_valid[static_cast<std::size_t>(j * kHistorySteps + t)] = f(7) != 0.f;
        state_in.col(j) = f.head(kMpStateFeatures);
        diff_in.col(j) = f.tail(5);
      }
      layers::lstm_step(state_, state_in, hs, cs);
      layers::lstm_step(diff_, diff_in, hd, cd);
    }
    Mat step_set = step_proj_(steps);
    Mat step_ctx = hs[0];
    step_mcg_.apply(step_set, equal_sets(B, kHistorySteps), step_valid, step_ctx);
    Mat cat(3 * D, B);
    cat << hs[0], hd[0], step_ctx;
    const Mat e = target_mlp_(cat);
    // Other agents and road segments, gated by the target: only the n present
    // elements of each target's set (padding would stay zero and out of the max).
    auto encode_set = [&](const std::vector<float> MultipathInputs::*feats, const int MultipathInputs::*count, int dim, const Linear& proj,
                          const Mcg& mcg) {
      std::vector<int> first(ub + 1, 0);
      for (int j = 0; j < B; ++j) first[static_cast<std::size_t>(j) + 1] = first[static_cast<std::size_t>(j)] + x[j].*count;
      Mat m(dim, first[ub]);
      for (int j = 0; j < B; ++j)
        m.middleCols(first[static_cast<std::size_t>(j)], x[j].*count) = Eigen::Map<const Mat>((x[j].*feats).data(), dim, x[j].*count);
      Mat set = proj(m);
      const std::vector<uint8_t> valid(static_cast<std::size_t>(first[ub]), 1);
      Mat context = e;
      mcg.apply(set, first, valid, context);
      return context;
    };
    const Mat a = encode_set(&MultipathInputs::agents, &MultipathInputs::n_agents, kMpAgentFeatures, agent_proj_, agent_mcg_);
    const Mat r = encode_set(&MultipathInputs::segments, &MultipathInputs::n_segments, kMpSegmentFeatures, road_proj_, road_mcg_);
    cat << e, a, r;
    const Mat context = context_mlp_(cat);
    // Decoders: anchors gated by the context; several are aggregated by attention.
    std::vector<Mat> modes;
    const std::vector<uint8_t> all(static_cast<std::size_t>(M) * ub, 1);
    for (int d = 0; d < c_.decoders; ++d) {
      Mat z = anchors_[static_cast<std::size_t>(d)].replicate(1, B);
      Mat zc = context;
      decoder_mcg_[static_cast<std::size_t>(d)].apply(z, equal_sets(B, M), all, zc);
      modes.push_back(std::move(z));
    }
    Mat z = modes.front();
    if (c_.decoders > 1) z = attend(modes, B);
    const Mat o = head_(z);  // [401, M B]
    for (int j = 0; j < B; ++j) {
      const int slot = slots[j];
      for (int m = 0; m < M; ++m) {
        for (int k = 0; k < kFutureSteps; ++k) {
          out.x[out.at(slot, m) + k] = o(k * 5, j * M + m) * c_.output_scale;
          out.y[out.at(slot, m) + k] = o(k * 5 + 1, j * M + m) * c_.output_scale;
        }
      }
      const Vec logits = o.block(kFutureSteps * 5, j * M, 1, M).transpose();
      const Vec ex = (logits.array() - logits.maxCoeff()).exp();
      for (int m = 0; m < M; ++m) out.prob[static_cast<std::size_t>(slot) * M + m] = ex(m) / ex.sum();
    }
  }

  // torch.nn.MultiheadAttention with the learned queries over every decoder's
  // modes, per target (target j's modes are columns [j M, (j + 1) M) of each).
  Mat attend(const std::vector<Mat>& modes, int B) const {
    const int D = c_.hidden, H = c_.attention_heads, dh = D / H, M = c_.modes;
    const int keys = static_cast<int>(modes.size()) * M;
    Mat kv(D, keys * B);
    for (int j = 0; j < B; ++j)
      for (std::size_t d = 0; d < modes.size(); ++d)
        kv.middleCols(j * keys + static_cast<int>(d) * M, M) = modes[d].middleCols(j * M, M);
    const Mat& q = q_;
    const Mat qkv = in_proj_(kv);  // rows D .. 2D: keys, 2D .. 3D: values
    Mat heads(D, M * B);
    const float scale = 1.0f / std::sqrt(static_cast<float>(dh));
    if (in_proj_.int8()) {
      const auto& kt = kernels::kernels();
      const std::size_t ld = static_cast<std::size_t>(3 * D);
      for (int j = 0; j < B; ++j) {
        const float* kvj = qkv.data() + static_cast<std::size_t>(j) * keys * ld;
        for (int h = 0; h < H; ++h)
          kt.attention_head(q.data() + h * dh, static_cast<std::size_t>(D), M, kvj + D + h * dh, ld, kvj + 2 * D + h * dh, ld, keys, dh, scale,
                            heads.data() + static_cast<std::size_t>(j) * M * D + h * dh, static_cast<std::size_t>(D));
      }
      return out_proj_(heads);
    }
    for (int j = 0; j < B; ++j) {
      const auto k = qkv.block(D, j * keys, D, keys), v = qkv.block(2 * D, j * keys, D, keys);
      for (int h = 0; h < H; ++h) {
        Mat s = (q.middleRows(h * dh, dh).transpose() * k.middleRows(h * dh, dh)) * scale;  // [M, keys]
        for (Eigen::Index i = 0; i < s.rows(); ++i) {
          const float mx = s.row(i).maxCoeff();
          s.row(i) = (s.row(i).array() - mx).exp();
          s.row(i) /= s.row(i).sum();
        }
        heads.block(h * dh, j * M, dh, M) = v.middleRows(h * dh, dh) * s.transpose();
      }
    }
    return out_proj_(heads);
  }

 private:
  MultipathConfig c_;
  std::string name_;
  std::vector<layers::LstmLayer> state_, diff_;
  Linear step_proj_, agent_proj_, road_proj_, out_proj_;
  Mcg step_mcg_, agent_mcg_, road_mcg_;
  Mlp target_mlp_, context_mlp_, head_;
  std::vector<Mat> anchors_;
  std::vector<Mcg> decoder_mcg_;
  QuantPlan plan_;
  quant::Dense in_proj_;
  Mat q_;  // the projected queries [D, M]
};

void add_mlp(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t in, int64_t hidden, int64_t out) {
  m[p + ".l1.weight"] = {"F32", {hidden, in}};
  m[p + ".l1.bias"] = {"F32", {hidden}};
  m[p + ".l2.weight"] = {"F32", {out, hidden}};
  m[p + ".l2.bias"] = {"F32", {out}};
}

void add_linear(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t in, int64_t out) {
  m[p + ".weight"] = {"F32", {out, in}};
  m[p + ".bias"] = {"F32", {out}};
}

void add_mcg(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t d, int blocks) {
  for (int k = 0; k < blocks; ++k) {
    add_mlp(m, p + ".s" + std::to_string(k), d, d, d);
    add_mlp(m, p + ".c" + std::to_string(k), d, d, d);
  }
}

void add_lstm(std::map<std::string, TensorSpec>& m, const std::string& p, int64_t in, int64_t h) {
  m[p + ".weight_ih_l0"] = {"F32", {4 * h, in}};
  m[p + ".weight_hh_l0"] = {"F32", {4 * h, h}};
  m[p + ".bias_ih_l0"] = {"F32", {4 * h}};
  m[p + ".bias_hh_l0"] = {"F32", {4 * h}};
}

}  // namespace

std::map<std::string, TensorSpec> multipath_tensor_specs(const MultipathConfig& c) {
  std::map<std::string, TensorSpec> m;
  const int64_t D = c.hidden;
  add_lstm(m, "state_lstm", kMpStateFeatures, D);
  add_lstm(m, "diff_lstm", 5, D);
  add_linear(m, "step_proj", kMpTargetFeatures, D);
  add_linear(m, "agent_proj", kMpAgentFeatures, D);
  add_linear(m, "road_proj", kMpSegmentFeatures, D);
  add_mcg(m, "step_mcg", D, c.mcg_blocks);
  add_mcg(m, "agent_mcg", D, c.mcg_blocks);
  add_mcg(m, "road_mcg", D, c.mcg_blocks);
  add_mlp(m, "target_mlp", 3 * D, D, D);
  add_mlp(m, "context_mlp", 3 * D, D, D);
  for (int d = 0; d < c.decoders; ++d) {
    m["anchors" + std::to_string(d)] = {"F32", {c.modes, D}};
    add_mcg(m, "decoder_mcg" + std::to_string(d), D, c.mcg_blocks);
  }
  if (c.decoders > 1) {
    m["queries"] = {"F32", {c.modes, D}};
    m["attention.in_proj_weight"] = {"F32", {3 * D, D}};
    m["attention.in_proj_bias"] = {"F32", {3 * D}};
    add_linear(m, "attention.out_proj", D, D);
  }
  add_mlp(m, "head", D, D, kFutureSteps * 5 + 1);
  return m;
}

std::unique_ptr<Predictor> make_engine_multipath(const TensorFile& f, const std::string& name, const std::string& where) {
  return std::make_unique<EngineMultipath>(f, MultipathConfig::from_json(weights_architecture(f, where)), name, where);
}

}  // namespace trajrobust
