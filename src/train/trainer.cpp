// trajrobust train: the learned models on libtorch, with validation minADE per
// epoch, the best weights kept, and a checkpoint to resume from.
#include "trajrobust/train.h"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <numeric>

#include "kernels/rng_spec.h"
#include "src/models/model_loading.h"
#include "src/train/torch_models.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/io.h"

namespace trajrobust {

namespace {

struct Sample {
  std::shared_ptr<const Shard> shard;
  uint32_t agent;
};

std::vector<Sample> load_samples(const std::vector<std::string>& shards) {
  std::vector<Sample> out;
  for (const auto& p : shards) {
    auto sh = Shard::open(p, Verify::kFull);
    for (uint32_t a : sh->target_agents()) out.push_back({sh, a});
  }
  return out;
}

// A deterministic permutation (Fisher-Yates on the project's counter-based generator).
std::vector<std::size_t> permutation(std::size_t n, uint64_t key) {
  std::vector<std::size_t> p(n);
  std::iota(p.begin(), p.end(), std::size_t{0});
  const auto k = kernels::rng::mix64(key);
  for (std::size_t i = n; i > 1; --i) {
    const uint64_t r = kernels::rng::mix64(k ^ i);
    std::swap(p[i - 1], p[r % i]);
  }
  return p;
}

// One minibatch's tensors for the LSTM.
struct LstmBatch {
  torch::Tensor features, start, future, valid;
};

LstmBatch lstm_tensors(const AgentBatch& b, const Perturbation& pert, uint64_t seed, const LstmConfig& c) {
  ModelInput in(b.capacity());
  build_model_input(b, pert, seed, in);
  const int n = b.size();
  LstmBatch t{torch::zeros({n, kHistorySteps, kLstmFeatures}), torch::zeros({n, 2}), torch::zeros({n, kFutureSteps, 2}),
              torch::zeros({n, kFutureSteps})};
  std::vector<float> fx(kFutureSteps), fy(kFutureSteps), fv(kFutureSteps);
  for (int s = 0; s < n; ++s) {
    lstm_features(in, s, c, t.features[s].data_ptr<float>());
    float x = 0, y = 0;
    last_position(in, s, x, y);
    t.start[s][0] = x * c.position_scale;
    t.start[s][1] = y * c.position_scale;
    future_in_frame(in, s, fx.data(), fy.data(), fv.data());
    float* fut = t.future[s].data_ptr<float>();
    float* val = t.valid[s].data_ptr<float>();
    for (int k = 0; k < kFutureSteps; ++k) {
      fut[2 * k] = fx[k];
      fut[2 * k + 1] = fy[k];
      // A target never observed has no frame to learn in.
      val[k] = in.observed(s) ? fv[k] : 0.f;
    }
  }
  return t;
}

// Mean L2 error over valid steps (the training loss, and minADE for one mode).
torch::Tensor masked_ade(const torch::Tensor& pred, const torch::Tensor& future, const torch::Tensor& valid) {
  const auto err = (pred - future).pow(2).sum(-1).add(1e-9).sqrt();  // [B, 80]
  return (err * valid).sum() / valid.sum().clamp_min(1.0);
}

AgentBatch gather(const std::vector<Sample>& samples, const std::vector<std::size_t>& idx, std::size_t begin, std::size_t end,
                  int capacity) {
  AgentBatch b(capacity);
  for (std::size_t i = begin; i < end; ++i) b.push(samples[idx[i]].shard, samples[idx[i]].agent);
  return b;
}

int pow2_at_least(std::size_t n) {
  int c = 1;
  while (static_cast<std::size_t>(c) < n) c <<= 1;
  return c;
}

}  // namespace

TrainResult train_model(const TrainConfig& cfg) {
  if (cfg.model != "lstm") throw Error("--model: training '" + cfg.model + "' is not supported yet (lstm is)");
  const std::string arch_name = cfg.architecture.empty() ? cfg.model : cfg.architecture;
  const nlohmann::json arch = architecture(arch_name);
  const LstmConfig c = LstmConfig::from_json(arch);
  const nlohmann::json train_defaults = arch.value("training", nlohmann::json::object());
  const int epochs = cfg.epochs > 0 ? cfg.epochs : train_defaults.value("epochs", 8);
  const int batch = cfg.batch_size > 0 ? cfg.batch_size : train_defaults.value("batch", 128);
  const double lr = cfg.learning_rate > 0 ? cfg.learning_rate : train_defaults.value("learning_rate", 1e-3);
  if (cfg.augment_ratio < 0 || cfg.augment_ratio > 1) throw Error("--augment-ratio: must be in [0, 1]");

  torch::Device device(torch::kCPU);
  if (cfg.device == "cuda") {
    if (!torch::cuda::is_available()) throw Error("--device cuda: this libtorch build has no CUDA device");
    device = torch::Device(torch::kCUDA);
  } else if (cfg.device != "cpu") {
    throw Error("--device: '" + cfg.device + "' is not cpu or cuda");
  }
  if (cfg.threads > 0) torch::set_num_threads(cfg.threads);
  torch::manual_seed(cfg.seed);

  const auto train = load_samples(cfg.train), val = load_samples(cfg.val);
  if (train.empty()) throw Error(cfg.train.front() + ": the training data has no tracks to predict");
  if (val.empty()) throw Error(cfg.val.front() + ": the validation data has no tracks to predict");

  torchm::LstmNet net(c);
  net->to(device);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(lr));

  // Provenance and configuration travel with the weights.
  nlohmann::ordered_json prov;
  prov["data"] = cfg.data_label;
  prov["train_targets"] = train.size();
  prov["val_targets"] = val.size();
  prov["seed"] = cfg.seed;
  prov["epochs"] = epochs;
  prov["batch"] = batch;
  prov["learning_rate"] = lr;
  std::vector<std::string> aug;
  for (const auto& p : cfg.augment) aug.push_back(p.label);
  prov["augment"] = aug;
  prov["augment_ratio"] = cfg.augment.empty() ? 0.0 : cfg.augment_ratio;
  prov["trajrobust_version"] = TRAJROBUST_VERSION;
  const std::string identity = prov.dump();  // what a resumable checkpoint must match

  const std::string ckpt = cfg.out + ".ckpt";
  TrainResult result;
  int start_epoch = 0;
  double best = std::numeric_limits<double>::infinity();
  if (std::filesystem::exists(ckpt + ".json")) {
    std::ifstream f(ckpt + ".json");
    const auto state = nlohmann::json::parse(f, nullptr, false);
    if (!state.is_discarded() && state.value("identity", "") == identity) {
      torch::load(net, ckpt + ".model.pt");
      torch::load(opt, ckpt + ".optim.pt");
      start_epoch = state["next_epoch"].get<int>();
      best = state["best"].get<double>();
      result.best_epoch = state["best_epoch"].get<int>();
      result.resumed = true;
    }
  }

  const Perturbation original = parse_perturbation("original");
  const auto t0 = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const int cap = pow2_at_least(static_cast<std::size_t>(batch));

  for (int epoch = start_epoch; epoch < epochs; ++epoch) {
    net->train();
    // Minibatches: every original sample, plus perturbed copies of a share of
    // them; each minibatch holds one kind, their order is shuffled.
    struct Job {
      std::size_t list, begin, end;
      int pert;  // -1 original
    };
    std::vector<std::vector<std::size_t>> lists;
    std::vector<Job> jobs;
    const uint64_t ekey = kernels::rng::mix64(cfg.seed * 1000003u + static_cast<uint64_t>(epoch));
    auto add_jobs = [&](std::vector<std::size_t> idx, int pert) {
      for (std::size_t b = 0; b < idx.size(); b += static_cast<std::size_t>(batch))
        jobs.push_back({lists.size(), b, std::min(idx.size(), b + static_cast<std::size_t>(batch)), pert});
      lists.push_back(std::move(idx));
    };
    add_jobs(permutation(train.size(), ekey), -1);
    for (std::size_t p = 0; p < cfg.augment.size(); ++p) {
      auto idx = permutation(train.size(), ekey ^ (0x51ED27u + p));
      idx.resize(static_cast<std::size_t>(std::llround(cfg.augment_ratio * static_cast<double>(train.size()))));
      add_jobs(std::move(idx), static_cast<int>(p));
    }
    const auto order = permutation(jobs.size(), ekey ^ 0xB47Cu);
    double loss_sum = 0;
    int steps = 0;
    for (std::size_t j = 0; j < order.size(); ++j) {
      const Job& job = jobs[order[j]];
      const AgentBatch b = gather(train, lists[job.list], job.begin, job.end, cap);
      const Perturbation& p = job.pert < 0 ? original : cfg.augment[static_cast<std::size_t>(job.pert)];
      const auto t = lstm_tensors(b, p, cfg.seed + static_cast<uint64_t>(epoch), c);
      opt.zero_grad();
      const auto pred = net->forward(t.features.to(device), t.start.to(device));
      const auto loss = masked_ade(pred, t.future.to(device), t.valid.to(device));
      loss.backward();
      torch::nn::utils::clip_grad_norm_(net->parameters(), 1.0);
      opt.step();
      loss_sum += loss.item<double>();
      ++steps;
      if (cfg.progress) cfg.progress(epoch + 1, epochs, static_cast<int>(j + 1), static_cast<int>(order.size()), loss_sum / steps, seconds());
    }

    // Validation minADE on original input.
    net->eval();
    double ade_sum = 0, weight = 0;
    {
      torch::NoGradGuard guard;
      std::vector<std::size_t> all(val.size());
      std::iota(all.begin(), all.end(), std::size_t{0});
      for (std::size_t b0 = 0; b0 < val.size(); b0 += static_cast<std::size_t>(batch)) {
        const auto b = gather(val, all, b0, std::min(val.size(), b0 + static_cast<std::size_t>(batch)), cap);
        const auto t = lstm_tensors(b, original, 0, c);
        const auto pred = net->forward(t.features.to(device), t.start.to(device)).cpu();
        const auto err = (pred - t.future).pow(2).sum(-1).sqrt();
        const auto per = (err * t.valid).sum(1) / t.valid.sum(1).clamp_min(1.0);
        const auto has = (t.valid.sum(1) > 0).to(torch::kFloat32);
        ade_sum += (per * has).sum().item<double>();
        weight += has.sum().item<double>();
      }
    }
    const double val_ade = ade_sum / std::max(weight, 1.0);
    const bool improved = val_ade < best;
    if (improved) {
      best = val_ade;
      result.best_epoch = epoch + 1;
      TensorFile f = torchm::to_tensors(*net);
      nlohmann::ordered_json p = prov;
      p["best_epoch"] = epoch + 1;
      p["val_min_ade"] = val_ade;
      f.metadata[kMetaModel] = cfg.model;
      f.metadata[kMetaArchitecture] = arch.dump();
      f.metadata[kMetaProvenance] = p.dump();
      write_safetensors(cfg.out, f);
    }
    // The resumable state: model, optimiser, where to go on.
    // Each part goes to a temp file first, the JSON that points at them last.
    torch::save(net, ckpt + ".model.pt.tmp");
    torch::save(opt, ckpt + ".optim.pt.tmp");
    std::filesystem::rename(ckpt + ".model.pt.tmp", ckpt + ".model.pt");
    std::filesystem::rename(ckpt + ".optim.pt.tmp", ckpt + ".optim.pt");
    nlohmann::json state = {{"identity", identity}, {"next_epoch", epoch + 1}, {"best", best}, {"best_epoch", result.best_epoch}};
    write_file_atomic(ckpt + ".json", state.dump());
    result.epochs_run = epoch + 1;
    if (cfg.epoch_done) cfg.epoch_done(epoch + 1, loss_sum / std::max(steps, 1), val_ade, improved, seconds());
  }
  result.best_val_min_ade = best;
  result.seconds = seconds();
  return result;
}

}  // namespace trajrobust
