// trajrobust train: the learned models on libtorch, with validation minADE per
// epoch, the best weights kept, and a checkpoint to resume from.
#include "trajrobust/train.h"

#include <tbb/parallel_for.h>

#include <chrono>
#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>

#include "kernels/rng_spec.h"
#include "src/models/model_loading.h"
#include "src/train/openblas.h"
#include "src/train/torch_models.h"
#include "trajrobust/batch.h"
#include "trajrobust/checksum.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/io.h"
#include "trajrobust/metrics.h"
#include "trajrobust/predictor.h"
#include "trajrobust/rasterizer.h"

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

// The ground-truth future of a minibatch in each target's agent frame.
void future_tensors(const ModelInput& in, torch::Tensor& future, torch::Tensor& valid) {
  const int n = in.batch->size();
  future = torch::zeros({n, kFutureSteps, 2});
  valid = torch::zeros({n, kFutureSteps});
  std::vector<float> fx(kFutureSteps), fy(kFutureSteps), fv(kFutureSteps);
  for (int s = 0; s < n; ++s) {
    future_in_frame(in, s, fx.data(), fy.data(), fv.data());
    float* fut = future[s].data_ptr<float>();
    float* val = valid[s].data_ptr<float>();
    for (int k = 0; k < kFutureSteps; ++k) {
      fut[2 * k] = fx[k];
      fut[2 * k + 1] = fy[k];
      val[k] = in.observed(s) ? fv[k] : 0.f;  // a target never observed has no frame to learn in
    }
  }
}

int all_cores() { return static_cast<int>(std::max(1u, std::thread::hardware_concurrency())); }

// What differs between models in training: inputs, forward pass, loss.
class Task {
 public:
  virtual ~Task() = default;
  virtual torch::nn::Module& module() = 0;
  // The model's input tensors (CPU) of a batch. Reads only `in` and the
  // configuration, so the next minibatch's inputs are built while this one trains.
  virtual std::vector<torch::Tensor> inputs(const ModelInput& in) const = 0;
  // Whether building inputs on a second thread pays: only where input building is a
  // large share of a step. A third busy thread on 2 cores slows libtorch's OpenMP
  // convolutions (MotionCNN: 147 s -> 326 s an epoch), while MultiPath++'s
  // nearest-segment features hide behind its small matrix products (21 s -> 13 s).
  virtual bool prefetch() const { return false; }
  // How the cores share a step. Data-parallel: each core runs a slice of the
  // minibatch forward and backward on one thread, and the slices' gradients are
  // summed in slice order. That suits models of many small products, where
  // threading each product leaves the cores spinning (the LSTM on OpenBLAS's two
  // threads: half its CPU time in sched_yield). It needs a loss that is a sum
  // over targets, and no batch statistics: MotionCNN's BatchNorm normalises over
  // the whole minibatch, so it threads each convolution on oneDNN instead.
  virtual bool data_parallel() const = 0;
  // libtorch's intra-op threads under TrainConfig::libtorch_defaults.
  virtual int reference_threads(int cores) const { return cores; }
  // Positions [B, M, 80, 2] (metres, agent frame) and mode logits [B, M] (zeros for one mode).
  virtual std::pair<torch::Tensor, torch::Tensor> forward(const std::vector<torch::Tensor>& x, torch::Device d) = 0;
  // The training loss of the targets of x, summed over them: the trainer divides
  // by the minibatch's valid steps. Forward and loss in one call with no state
  // between calls, so slices of a minibatch can run on threads at once.
  virtual torch::Tensor loss_sum(const std::vector<torch::Tensor>& x, const torch::Tensor& future, const torch::Tensor& valid,
                                 torch::Device d) = 0;
  virtual void save(const std::string& path) = 0;
  virtual void load(const std::string& path) = 0;
};

class LstmTask final : public Task {
 public:
  LstmTask(const nlohmann::json& arch, bool stepped) : c_(LstmConfig::from_json(arch)), net_(c_), stepped_(stepped) {}
  torch::nn::Module& module() override { return *net_; }
  bool data_parallel() const override { return true; }
  // Whole-minibatch, the LSTM's work is OpenBLAS's GEMMs on OpenBLAS's own
  // threads; libtorch's OpenMP threads around them only spin against those (an
  // epoch of 400 scenes took 41 s on 2 libtorch threads, 9.4 s on 1).
  int reference_threads(int) const override { return 1; }
  std::vector<torch::Tensor> inputs(const ModelInput& in) const override {
    const auto [features, start] = net_->inputs(in);
    return {features, start};
  }
  std::pair<torch::Tensor, torch::Tensor> forward(const std::vector<torch::Tensor>& x, torch::Device d) override {
    auto pos = (stepped_ ? net_->forward_stepped(x[0].to(d), x[1].to(d)) : net_->forward(x[0].to(d), x[1].to(d))).unsqueeze(1);
    return {pos, torch::zeros({pos.size(0), 1}, pos.options())};
  }
  // The L2 error over valid steps: ADE, which is what the study measures.
  torch::Tensor loss_sum(const std::vector<torch::Tensor>& x, const torch::Tensor& future, const torch::Tensor& valid,
                         torch::Device d) override {
    const auto err = (forward(x, d).first.squeeze(1) - future).pow(2).sum(-1).add(1e-9).sqrt();
    return (err * valid).sum();
  }
  void save(const std::string& p) override { torch::save(net_, p); }
  void load(const std::string& p) override { torch::load(net_, p); }

 private:
  LstmConfig c_;
  torchm::LstmNet net_;
  bool stepped_;
};

// On the CPU the tuned path's stem reads the rasters' patches
// (forward_patches: only what each raster drew); on a CUDA device, and in the
// reference (NCHW, libtorch's whole-raster stem), the images.
class MotionCnnTask final : public Task {
 public:
  MotionCnnTask(const nlohmann::json& arch, bool nchw, bool cpu)
      : c_(MotionCnnConfig::from_json(arch)), net_(c_), nchw_(nchw), patches_(cpu && !nchw) {
    if (nchw_) net_->channels_last(false);
  }
  torch::nn::Module& module() override { return *net_; }
  std::vector<torch::Tensor> inputs(const ModelInput& in) const override {
    if (patches_) {
      auto [patches, blocks] = net_->patches(in);
      return {patches, blocks};
    }
    return {net_->images(in, !nchw_)};
  }
  bool data_parallel() const override { return false; }
  std::pair<torch::Tensor, torch::Tensor> forward(const std::vector<torch::Tensor>& x, torch::Device d) override {
    return patches_ ? net_->forward_patches(x[0], x[1]) : net_->forward(x[0].to(d));
  }
  // MotionCNN's multimodal negative log-likelihood with unit variance.
  torch::Tensor loss_sum(const std::vector<torch::Tensor>& x, const torch::Tensor& future, const torch::Tensor& valid,
                         torch::Device d) override {
    const auto [pos, logits] = forward(x, d);
    const auto err2 = ((pos - future.unsqueeze(1)).pow(2).sum(-1) * valid.unsqueeze(1)).sum(-1);  // [B, M]
    const auto ll = torch::log_softmax(logits, 1) - 0.5 * err2;
    return -torch::logsumexp(ll, 1).sum();
  }
  void save(const std::string& p) override { torch::save(net_, p); }
  void load(const std::string& p) override {
    torch::load(net_, p);
    net_->channels_last(!nchw_);
  }

 private:
  MotionCnnConfig c_;
  torchm::MotionCnnNet net_;
  bool nchw_, patches_;
};

class MultipathTask final : public Task {
 public:
  MultipathTask(const nlohmann::json& arch, bool libtorch_layers) : c_(MultipathConfig::from_json(arch)), net_(c_) {
    net_->libtorch_layers(libtorch_layers);
  }
  torch::nn::Module& module() override { return *net_; }
  std::vector<torch::Tensor> inputs(const ModelInput& in) const override {
    const auto t = torchm::multipath_tensors(in, c_);
    return {t.target, t.agents, t.agent_mask, t.segments, t.segment_mask};
  }
  bool prefetch() const override { return true; }
  bool data_parallel() const override { return true; }
  std::pair<torch::Tensor, torch::Tensor> forward(const std::vector<torch::Tensor>& x, torch::Device d) override {
    auto out = run(x, d);
    return {std::get<0>(out), std::get<3>(out)};
  }
  // Gaussian-mixture negative log-likelihood over the valid steps.
  torch::Tensor loss_sum(const std::vector<torch::Tensor>& x, const torch::Tensor& future, const torch::Tensor& valid,
                         torch::Device dev) override {
    const auto [mean, log_sigma, rho, logits] = run(x, dev);
    const auto d = future.unsqueeze(1) - mean;  // [B, M, 80, 2]
    const auto sx = log_sigma.select(3, 0), sy = log_sigma.select(3, 1);
    const auto zx = d.select(3, 0) / sx.exp(), zy = d.select(3, 1) / sy.exp();
    const auto one_m_r2 = 1 - rho.pow(2);
    const auto nll = std::log(2 * 3.14159265358979) + sx + sy + 0.5 * one_m_r2.log() +
                     (zx.pow(2) + zy.pow(2) - 2 * rho * zx * zy) / (2 * one_m_r2);  // [B, M, 80]
    const auto ll = torch::log_softmax(logits, 1) - (nll * valid.unsqueeze(1)).sum(-1);
    return -torch::logsumexp(ll, 1).sum();
  }
  void save(const std::string& p) override { torch::save(net_, p); }
  void load(const std::string& p) override { torch::load(net_, p); }

 private:
  std::tuple<torch::Tensor, torch::Tensor, torch::Tensor, torch::Tensor> run(const std::vector<torch::Tensor>& x, torch::Device d) {
    return net_->forward(x[0].to(d), x[1].to(d), x[2].to(d), x[3].to(d), x[4].to(d));
  }
  MultipathConfig c_;
  torchm::MultipathNet net_;
};

std::unique_ptr<Task> make_task(const std::string& model, const nlohmann::json& arch, bool libtorch_defaults, torch::Device device) {
  if (model == "lstm") return std::make_unique<LstmTask>(arch, libtorch_defaults);
  if (model == "motioncnn") return std::make_unique<MotionCnnTask>(arch, libtorch_defaults, device.is_cpu());
  if (model == "multipath" || model == "multipath_ens") return std::make_unique<MultipathTask>(arch, libtorch_defaults);
  throw Error("--model: training '" + model + "' is not supported (lstm, motioncnn, multipath, multipath_ens)");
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

// A training minibatch ready for the forward pass.
struct Minibatch {
  explicit Minibatch(AgentBatch b) : batch(std::move(b)), in(batch.capacity()) {}
  AgentBatch batch;
  ModelInput in;  // points at `batch`: a Minibatch never moves (held by unique_ptr)
  torch::Tensor future, valid;
  std::vector<torch::Tensor> x;
};

// One persistent worker thread that builds the next minibatch (so its
// thread-local scratch lives for the whole run). submit() then wait(),
// strictly alternating; an exception in the job is rethrown by wait().
// Without a thread, wait() runs the job on the caller's thread.
class Prefetcher {
 public:
  explicit Prefetcher(bool threaded) {
    if (threaded) thread_ = std::thread([this] { loop(); });
  }
  ~Prefetcher() {
    if (!thread_.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  void submit(std::function<std::unique_ptr<Minibatch>()> job) {
    if (!thread_.joinable()) {
      job_ = std::move(job);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      job_ = std::move(job);
      ready_ = false;
    }
    cv_.notify_all();
  }
  std::unique_ptr<Minibatch> wait() {
    if (!thread_.joinable()) return std::exchange(job_, nullptr)();
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return ready_; });
    ready_ = false;
    if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
    return std::move(result_);
  }

 private:
  void loop() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      cv_.wait(lock, [this] { return stop_ || job_ != nullptr; });
      if (stop_) return;
      auto job = std::move(job_);
      job_ = nullptr;
      lock.unlock();
      std::unique_ptr<Minibatch> r;
      std::exception_ptr e;
      try {
        r = job();
      } catch (...) {
        e = std::current_exception();
      }
      lock.lock();
      result_ = std::move(r);
      error_ = e;
      ready_ = true;
      cv_.notify_all();
    }
  }
  std::mutex mu_;
  std::condition_variable cv_;
  std::function<std::unique_ptr<Minibatch>()> job_;
  std::unique_ptr<Minibatch> result_;
  std::exception_ptr error_;
  bool ready_ = false, stop_ = false;
  std::thread thread_;  // last: started after the members it uses
};

// The numbers one run trains with: the flags, or the architecture's training recipe.
struct Schedule {
  int epochs = 0, batch = 0;
  double lr = 0;
  // Cosine learning-rate decay over the epochs: the late epochs settle instead of jumping around.
  double epoch_lr(int epoch) const { return lr * 0.5 * (1.0 + std::cos(3.14159265358979 * epoch / epochs)); }
};

Schedule resolve_schedule(const TrainConfig& cfg, const nlohmann::json& arch, const std::string& arch_name) {
  const std::string where = architectures_path() + ": " + arch_name;
  if (!arch.contains("training") || !arch["training"].is_object()) throw Error(where + " has no \"training\" block");
  const auto& t = arch["training"];
  auto recipe = [&](const char* key) {
    if (!t.contains(key) || !t[key].is_number() || t[key].get<double>() <= 0)
      throw Error(where + ": \"training\" has no positive \"" + key + "\"");
    return t[key].get<double>();
  };
  Schedule s;
  s.epochs = cfg.epochs > 0 ? cfg.epochs : static_cast<int>(recipe("epochs"));
  s.batch = cfg.batch_size > 0 ? cfg.batch_size : static_cast<int>(recipe("batch"));
  s.lr = cfg.learning_rate > 0 ? cfg.learning_rate : recipe("learning_rate");
  return s;
}

torch::Device resolve_device(const std::string& device) {
  if (device == "cpu") return torch::Device(torch::kCPU);
  if (device != "cuda") throw Error("--device: '" + device + "' is not cpu or cuda");
  if (!torch::cuda::is_available()) throw Error("--device cuda: this libtorch build has no CUDA device");
  return torch::Device(torch::kCUDA);
}

// The shards' contents, by their verified column checksums: what a checkpoint
// was trained on, wherever the files now are.
std::string data_fingerprint(const std::vector<Sample>& samples) {
  std::set<const Shard*> seen;
  uint32_t h = 0;
  for (const auto& s : samples) {
    if (!seen.insert(s.shard.get()).second) continue;
    h = shard_fingerprint(*s.shard, h);
  }
  return std::to_string(seen.size()) + ":" + std::to_string(h);
}

// The resumable state beside the weights (CheckpointFiles, train.h).
// It resumes only a run of the same model, architecture, recipe and data.
struct Checkpoint {
  std::string weights;   // FILE
  std::string identity;  // what a saved state must match
  std::string file(std::string_view suffix) const { return weights + std::string(suffix); }

  bool load(Task& task, torch::optim::Adam& opt, int& next_epoch, double& best, int& best_epoch) const {
    if (!std::filesystem::exists(file(CheckpointFiles::kState))) return false;
    // The best weights are only in FILE (the checkpoint holds the last
    // epoch's): without it, resuming would report weights it never writes
    // again (a finished run resumed with nothing to do), so the run starts over.
    if (!std::filesystem::exists(weights)) return false;
    std::ifstream f(file(CheckpointFiles::kState));
    const auto state = nlohmann::json::parse(f, nullptr, false);
    if (state.is_discarded() || state.value("identity", "") != identity) return false;
    // libtorch's text (with its backtrace, which the CLI moves to a log) after the file it is about.
    const auto load = [](const std::string& path, auto&& f) {
      try {
        f(path);
      } catch (const c10::Error& e) {
        throw std::runtime_error(path + ": cannot resume from this checkpoint: " + e.what());
      }
    };
    load(file(CheckpointFiles::kModel), [&](const std::string& p) { task.load(p); });
    load(file(CheckpointFiles::kOptimizer), [&](const std::string& p) { torch::load(opt, p); });
    next_epoch = state["next_epoch"].get<int>();
    best = state["best"].get<double>();
    best_epoch = state["best_epoch"].get<int>();
    return true;
  }
  // Each part goes to a temp file first, the JSON that points at them last.
  void save(Task& task, torch::optim::Adam& opt, int next_epoch, double best, int best_epoch) const {
    const std::string model = file(CheckpointFiles::kModel), optim = file(CheckpointFiles::kOptimizer);
    task.save(model + ".tmp");
    torch::save(opt, optim + ".tmp");
    std::filesystem::rename(model + ".tmp", model);
    std::filesystem::rename(optim + ".tmp", optim);
    const nlohmann::json state = {{"identity", identity}, {"next_epoch", next_epoch}, {"best", best}, {"best_epoch", best_epoch}};
    write_file_atomic(file(CheckpointFiles::kState), state.dump());
  }
};

// One epoch's minibatches: every original sample, plus perturbed copies of a
// share of them; each minibatch holds one kind, their order is shuffled. A
// prefetch job holds the plan it reads, so the plan outlives the job even when
// a training step throws.
struct EpochPlan {
  struct Job {
    std::size_t list, begin, end;
    int pert;  // -1 original
  };
  int epoch = 0;
  std::vector<std::vector<std::size_t>> lists;
  std::vector<Job> jobs;
  std::vector<std::size_t> order;
};

std::shared_ptr<const EpochPlan> plan_epoch(const TrainConfig& cfg, std::size_t n_train, int batch, int epoch) {
  auto plan = std::make_shared<EpochPlan>();
  plan->epoch = epoch;
  const uint64_t ekey = kernels::rng::mix64(cfg.seed * 1000003u + static_cast<uint64_t>(epoch));
  auto add_jobs = [&](std::vector<std::size_t> idx, int pert) {
    for (std::size_t b = 0; b < idx.size(); b += static_cast<std::size_t>(batch))
      plan->jobs.push_back({plan->lists.size(), b, std::min(idx.size(), b + static_cast<std::size_t>(batch)), pert});
    plan->lists.push_back(std::move(idx));
  };
  add_jobs(permutation(n_train, ekey), -1);
  for (std::size_t p = 0; p < cfg.augment.size(); ++p) {
    auto idx = permutation(n_train, ekey ^ (0x51ED27u + p));
    idx.resize(static_cast<std::size_t>(std::llround(cfg.augment_ratio * static_cast<double>(n_train))));
    add_jobs(std::move(idx), static_cast<int>(p));
  }
  plan->order = permutation(plan->jobs.size(), ekey ^ 0xB47Cu);
  return plan;
}

// Provenance and configuration travel with the weights.
nlohmann::ordered_json provenance(const TrainConfig& cfg, const Schedule& s, std::size_t n_train, std::size_t n_val) {
  nlohmann::ordered_json prov;
  prov["data"] = cfg.data_label;
  prov["train_targets"] = n_train;
  prov["val_targets"] = n_val;
  prov["seed"] = cfg.seed;
  prov["epochs"] = s.epochs;
  prov["batch"] = s.batch;
  prov["learning_rate"] = s.lr;
  std::vector<std::string> aug;
  for (const auto& p : cfg.augment) aug.push_back(p.label);
  prov["augment"] = aug;
  prov["augment_ratio"] = cfg.augment.empty() ? 0.0 : cfg.augment_ratio;
  prov["trajrobust_version"] = TRAJROBUST_VERSION;
  return prov;
}

// One step's gradients into the parameters' .grad, and its loss, in `parts`
// slices of the minibatch (torchm::sliced_backward).
double backward_step(Task& task, const std::vector<torch::Tensor>& params, const Minibatch& mb, torch::Device device,
                     int parts) {
  const auto future = mb.future.to(device), valid = mb.valid.to(device);
  const auto steps = valid.sum().clamp_min(1.0);
  return torchm::sliced_backward(params, future.size(0), parts, [&](int64_t b0, int64_t len) {
    if (parts == 1) return task.loss_sum(mb.x, future, valid, device) / steps;  // whole: inputs need not be per target (MotionCNN's patches)
    std::vector<torch::Tensor> x;
    for (const auto& t : mb.x) x.push_back(t.narrow(0, b0, len));
    return task.loss_sum(x, future.narrow(0, b0, len), valid.narrow(0, b0, len), device) / steps;
  });
}

// Validation minADE on original input: the sweep's own metric
// (compute_metrics, docs/metrics.md) on the predictions in the world frame,
// averaged over the scored targets. Data-parallel models validate `parts`
// batches at a time; each batch's sum is added in batch order.
double validate(Task& task, const std::vector<Sample>& val, int batch, int cap, torch::Device device, RoadSceneCache& roads,
                int parts) {
  const Perturbation original = parse_perturbation("original");
  task.module().eval();
  std::vector<std::size_t> all(val.size());
  std::iota(all.begin(), all.end(), std::size_t{0});
  const std::size_t per = static_cast<std::size_t>(batch), n_batches = (val.size() + per - 1) / per;
  std::vector<std::pair<double, std::size_t>> sums(n_batches, {0.0, 0});  // (minADE sum, targets scored)
  auto one = [&](std::size_t bi) {
    torch::NoGradGuard guard;  // per thread
    std::vector<TrajectoryMetrics> metrics(static_cast<std::size_t>(cap));
    const std::size_t b0 = bi * per;
    const auto b = gather(val, all, b0, std::min(val.size(), b0 + per), cap);
    ModelInput in(b.capacity());
    in.roads = &roads;
    build_model_input(b, original, 0, in);
    const auto pos = std::get<0>(task.forward(task.inputs(in), device)).cpu().contiguous();  // [B, M, 80, 2], agent frame
    Prediction pred(b.capacity(), static_cast<int>(pos.size(1)));
    const std::vector<float> prob(static_cast<std::size_t>(b.size()) * static_cast<std::size_t>(pred.modes), 0.f);
    copy_modes(pos.data_ptr<float>(), prob.data(), b.size(), pred);
    pred.to_world(in);
    compute_metrics(b, in, pred, MetricCompat::kStandard, metrics.data());
    for (int s = 0; s < b.size(); ++s)
      if (metrics[static_cast<std::size_t>(s)].scored) {
        sums[bi].first += metrics[static_cast<std::size_t>(s)].min_ade;
        ++sums[bi].second;
      }
  };
  if (parts > 1)
    tbb::parallel_for(std::size_t{0}, n_batches, one);
  else
    for (std::size_t bi = 0; bi < n_batches; ++bi) one(bi);
  double ade_sum = 0;
  std::size_t scored = 0;
  for (const auto& [sum, n] : sums) {
    ade_sum += sum;
    scored += n;
  }
  return ade_sum / static_cast<double>(std::max<std::size_t>(scored, 1));
}

}  // namespace

TrainResult torch_train_model(const TrainConfig& cfg) {
  const std::string arch_name = cfg.architecture.empty() ? cfg.model : cfg.architecture;
  const nlohmann::json arch = architecture(arch_name);
  const std::string model_type = cfg.model == "multipath_ens" ? "multipath" : cfg.model;
  if (arch.value("type", "") != model_type)
    throw Error("--architecture: '" + arch_name + "' is a " + arch.value("type", "?") + ", not a " + cfg.model);
  torch::manual_seed(cfg.seed);  // before the model's random initialisation
  const torch::Device device = resolve_device(cfg.device);
  const auto task = make_task(cfg.model, arch, cfg.libtorch_defaults, device);
  const Schedule schedule = resolve_schedule(cfg, arch, arch_name);
  if (cfg.augment_ratio < 0 || cfg.augment_ratio > 1) throw Error("--augment-ratio: must be in [0, 1]");
  // The cores: libtorch's intra-op threads, or slices of each step (data-parallel).
  const int cores = cfg.threads > 0 ? cfg.threads : all_cores();
  const int parts = task->data_parallel() && !cfg.libtorch_defaults ? cores : 1;
  torch::set_num_threads(cfg.libtorch_defaults ? task->reference_threads(cores) : task->data_parallel() ? 1 : cores);
  // OpenBLAS on one thread on the tuned path: data-parallel slices run their
  // products on their own threads, and MotionCNN's only products are its head's,
  // too small to share, while OpenBLAS's idle threads wait by calling
  // sched_yield on the cores oneDNN's convolutions need.
  const openblas::SingleThreaded blas(!cfg.libtorch_defaults);

  const auto train = load_samples(cfg.train), val = load_samples(cfg.val);
  if (train.empty()) throw Error(cfg.train.front() + ": the training data has no tracks to predict");
  if (val.empty()) throw Error(cfg.val.front() + ": the validation data has no tracks to predict");
  // Minibatches draw scenes at random: keep every scene's road index (built on
  // first use) for the run instead of rebuilding it for nearly every sample.
  std::size_t scenes = 0;
  std::set<const Shard*> shards;
  for (const auto* samples : {&train, &val})
    for (const auto& s : *samples)
      if (shards.insert(s.shard.get()).second) scenes += s.shard->num_scenes();
  RoadSceneCache roads(std::min<std::size_t>(scenes, kMaxTrainingRoadScenes));

  task->module().to(device);
  const std::vector<torch::Tensor> params = task->module().parameters();
  torch::optim::Adam opt(params, torch::optim::AdamOptions(schedule.lr));
  const nlohmann::ordered_json prov = provenance(cfg, schedule, train.size(), val.size());
  nlohmann::ordered_json recipe = prov;
  recipe.erase("data");  // a path: the data is identified by its contents instead
  const Checkpoint ckpt{cfg.out, nlohmann::ordered_json{{"model", cfg.model},
                                                                  {"architecture", arch},
                                                                  {"train", data_fingerprint(train)},
                                                                  {"val", data_fingerprint(val)},
                                                                  {"recipe", recipe}}
                                               .dump()};
  TrainResult result;
  int start_epoch = 0;
  double best = std::numeric_limits<double>::infinity();
  result.resumed = ckpt.load(*task, opt, start_epoch, best, result.best_epoch);

  const Perturbation original = parse_perturbation("original");
  const auto t0 = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const int cap = pow2_at_least(static_cast<std::size_t>(schedule.batch));
  // Builds minibatch j of an epoch. It reads the plan it is given (owned by the
  // job) and what is declared above, which outlives the prefetcher below.
  auto prepare = [&](const EpochPlan& plan, std::size_t j) {
    const auto& job = plan.jobs[plan.order[j]];
    auto m = std::make_unique<Minibatch>(gather(train, plan.lists[job.list], job.begin, job.end, cap));
    const Perturbation& p = job.pert < 0 ? original : cfg.augment[static_cast<std::size_t>(job.pert)];
    m->in.roads = &roads;
    build_model_input(m->batch, p, cfg.seed + static_cast<uint64_t>(plan.epoch), m->in);
    future_tensors(m->in, m->future, m->valid);
    m->x = task->inputs(m->in);
    return m;
  };
  Prefetcher prefetch(task->prefetch());

  for (int epoch = start_epoch; epoch < schedule.epochs; ++epoch) {
    task->module().train();
    for (auto& group : opt.param_groups())
      static_cast<torch::optim::AdamOptions&>(group.options()).lr(schedule.epoch_lr(epoch));
    const auto plan = plan_epoch(cfg, train.size(), schedule.batch, epoch);
    const std::size_t n_steps = plan->order.size();
    // Minibatch j + 1's inputs are built on the prefetch thread while j trains.
    double loss_sum = 0;
    int steps = 0;
    if (n_steps > 0) prefetch.submit([&prepare, plan] { return prepare(*plan, 0); });
    for (std::size_t j = 0; j < n_steps; ++j) {
      const std::unique_ptr<Minibatch> mb = prefetch.wait();
      if (j + 1 < n_steps) prefetch.submit([&prepare, plan, j] { return prepare(*plan, j + 1); });
      opt.zero_grad();
      loss_sum += backward_step(*task, params, *mb, device, parts);
      torch::nn::utils::clip_grad_norm_(params, 1.0);
      opt.step();
      ++steps;
      if (cfg.progress)
        cfg.progress(epoch + 1, schedule.epochs, static_cast<int>(j + 1), static_cast<int>(n_steps), loss_sum / steps, seconds());
    }

    const double val_ade = validate(*task, val, schedule.batch, cap, device, roads, parts);
    const bool improved = val_ade < best;
    if (improved) {
      best = val_ade;
      result.best_epoch = epoch + 1;
      TensorFile f = torchm::to_tensors(task->module());
      nlohmann::ordered_json p = prov;
      p["best_epoch"] = epoch + 1;
      p["val_min_ade"] = val_ade;
      f.metadata[kMetaModel] = cfg.model;
      f.metadata[kMetaArchitecture] = arch.dump();
      f.metadata[kMetaProvenance] = p.dump();
      write_safetensors(cfg.out, f);
    }
    ckpt.save(*task, opt, epoch + 1, best, result.best_epoch);
    result.epochs_run = epoch + 1;
    if (cfg.epoch_done) cfg.epoch_done(epoch + 1, loss_sum / std::max(steps, 1), val_ade, improved, seconds());
  }
  // Every epoch's validation minADE non-finite (a diverged run): no epoch
  // improved on infinity, so no weights were written, and saying where they
  // are would be false.
  if (result.best_epoch == 0 && schedule.epochs > 0)
    throw Error(cfg.out + ": no epoch's validation minADE was finite (the training diverged), so no weights were written");
  result.best_val_min_ade = best;
  result.seconds = seconds();
  return result;
}

}  // namespace trajrobust
