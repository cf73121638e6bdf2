// The learned models' training: the hand-written pieces (the patch stem, the
// LSTM's decoder, MultiPath++'s layers and history LSTMs, the sliced step)
// against libtorch's gradients, and how `train` behaves (the loss, its bytes,
// resuming, threads, augmentation). The fixture: tests/learned_fixture.h.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <chrono>
#include <thread>

#include <filesystem>
#include <map>
#include <fstream>

#include "tests/learned_fixture.h"
#include "trajrobust/batch.h"
#include "trajrobust/error.h"
#include "trajrobust/raster.h"
#include "trajrobust/rasterizer.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/scene_context.h"

namespace trajrobust {
namespace {

using learned_tests::Learned;

// Training's MotionCNN input is built on the cores in parallel, channels-last
// (and planar for the benchmark's reference): each target's image must be its
// own raster, pixel for pixel, as one thread draws it.
TEST_F(Learned, MotionCnnImagesBuiltInParallelAreEachTargetsRaster) {
  torchm::MotionCnnNet net(MotionCnnConfig::from_json(architecture("motioncnn")));
  BatchReader reader(list_shards({dir_->file("val")}), 64);
  AgentBatch batch(64);
  ASSERT_TRUE(reader.next(batch));
  RoadSceneCache roads(16);  // as training shares one: the images are built in parallel
  for (const char* p : {"original", "observation_dropout:p=0.5"}) {
    ModelInput in(64);
    in.roads = &roads;
    build_model_input(batch, parse_perturbation(p), 0, in);
    const torch::Tensor images = net->images(in);
    ASSERT_EQ(images.size(0), batch.size());
    ASSERT_TRUE(images.is_contiguous(torch::MemoryFormat::ChannelsLast));
    const torch::Tensor planar = images.contiguous();  // [B][25][224][224], as the rasterizer writes
    // The NCHW images (the benchmark's reference) are the same values, built planar.
    const torch::Tensor nchw = net->images(in, false);
    ASSERT_TRUE(nchw.is_contiguous());
    EXPECT_TRUE(torch::equal(nchw, planar));
    std::vector<float> want(raster::kFloats);
    SceneContext ctx;
    int observed = 0;
    for (int s = 0; s < batch.size(); ++s) {
      std::fill(want.begin(), want.end(), 0.f);
      if (in.observed(s)) {
        ++observed;
        rasterize(in, s, net->config.raster, ctx, want.data());
      }
      EXPECT_EQ(std::memcmp(planar.data_ptr<float>() + static_cast<std::size_t>(s) * raster::kFloats, want.data(),
                            raster::kFloats * sizeof(float)),
                0)
          << p << ": target " << s;
    }
    EXPECT_GT(observed, 1) << p;
  }
}

// The gradients of `leaves` (cleared first) from backpropagating loss(y),
// where y = f() is kept for the caller: how the tests below compare a
// hand-written backward with libtorch's.
std::vector<torch::Tensor> gradients_of(const std::vector<torch::Tensor>& leaves, const std::function<torch::Tensor()>& f,
                                        const std::function<torch::Tensor(const torch::Tensor&)>& loss, torch::Tensor& y) {
  for (auto p : leaves) p.mutable_grad() = torch::Tensor();
  y = f();
  loss(y).backward();
  std::vector<torch::Tensor> g;
  for (const auto& p : leaves) g.push_back(p.grad().clone());
  return g;
}
torch::Tensor sum_of_squares(const torch::Tensor& y) { return y.pow(2).sum(); }

// Equal up to float rounding of another summation order: relative to the largest entry.
bool close_to_largest(const torch::Tensor& got, const torch::Tensor& want, double relative = 1e-5, double absolute = 1e-7) {
  return (got - want).abs().max().item<double>() <= relative * want.abs().max().item<double>() + absolute;
}

// Training's MotionCNN stem reads the rasters' patches (forward_patches):
// the same network as libtorch's convolution of the whole images, forward and
// in every parameter's gradient, to float rounding; its own bytes do not
// depend on libtorch's thread count.
TEST_F(Learned, MotionCnnStemOnPatchesIsLibtorchsConvolutionForwardAndBackward) {
  torch::manual_seed(5);
  torchm::MotionCnnNet net(MotionCnnConfig::from_json(architecture("motioncnn")));
  BatchReader reader(list_shards({dir_->file("val")}), 16);
  AgentBatch batch(16);
  ASSERT_TRUE(reader.next(batch));
  RoadSceneCache roads(16);
  ModelInput in(16);
  in.roads = &roads;
  build_model_input(batch, parse_perturbation("observation_dropout:p=0.5"), 0, in);
  const torch::Tensor images = net->images(in);
  const auto [patches, blocks] = net->patches(in);
  ASSERT_EQ(blocks.size(0), batch.size());
  const auto params = net->parameters();
  // Positions and logits side by side, and every parameter's gradient of their sum of squares.
  const auto outputs = [&](bool on_patches) {
    const auto [pos, logits] = on_patches ? net->forward_patches(patches, blocks) : net->forward(images);
    return torch::cat({pos.flatten(), logits.flatten()});
  };
  const int threads = at::get_num_threads();
  torch::Tensor dense_y, sparse_y, one_thread_y;
  const auto dense = gradients_of(params, [&] { return outputs(false); }, sum_of_squares, dense_y);
  const auto sparse = gradients_of(params, [&] { return outputs(true); }, sum_of_squares, sparse_y);
  at::set_num_threads(1);
  const auto one_thread = gradients_of(params, [&] { return outputs(true); }, sum_of_squares, one_thread_y);
  at::set_num_threads(threads);
  // Ten times close_to_largest's default: the patch stem sums in another
  // order, and the difference then passes through the whole network.
  const auto close = [](const torch::Tensor& got, const torch::Tensor& want) { return close_to_largest(got, want, 1e-4, 1e-6); };
  EXPECT_TRUE(close(sparse_y, dense_y));
  EXPECT_TRUE(torch::equal(sparse_y, one_thread_y)) << "the outputs differ between 1 and " << threads << " threads";
  ASSERT_EQ(dense.size(), sparse.size());
  for (std::size_t i = 0; i < dense.size(); ++i) {
    EXPECT_TRUE(close(sparse[i], dense[i])) << "parameter " << i;
    EXPECT_TRUE(torch::equal(sparse[i], one_thread[i])) << "parameter " << i << "'s gradient differs between 1 and " << threads << " threads";
  }
  // The stem's weight (the first parameter) has the gradient the patches carry: nonzero, in the parameter's shape.
  EXPECT_GT(sparse[0].abs().max().item<double>(), 0.0);
  EXPECT_EQ(sparse[0].sizes(), net->stem_conv->weight.sizes());
  // Without gradients (validation) the same outputs.
  torch::NoGradGuard guard;
  EXPECT_TRUE(torch::equal(outputs(true), sparse_y.detach()));
}

// A shipped-architecture LSTM at its random initialisation, with random inputs
// and targets for n agents.
struct RandomLstmCase {
  RandomLstmCase(uint64_t seed, int64_t n)
      : net((torch::manual_seed(seed), LstmConfig::from_json(architecture("lstm")))),
        features(torch::randn({n, kHistorySteps, net->config.num_features()})),
        start(torch::randn({n, 2})),
        target(torch::randn({n, kFutureSteps, 2})) {}
  torchm::LstmNet net;
  torch::Tensor features, start, target;
};

// The LSTM's decoder with its hand-written backward through time is libtorch's
// own LSTM stepped 80 times, forward and backward (to float rounding); its
// inference pass is its training pass's bytes.
TEST_F(Learned, LstmDecoderIsLibtorchsLstmSteppedForwardAndBackward) {
  RandomLstmCase c(5, 16);
  auto& net = c.net;
  const auto &features = c.features, &start = c.start, &target = c.target;
  const std::vector<torch::Tensor> params = net->parameters();
  const auto loss = [&](const torch::Tensor& pos) { return (pos - target).pow(2).sum(); };
  torch::Tensor want_pos, got_pos;
  const auto want = gradients_of(params, [&] { return net->forward_stepped(features, start); }, loss, want_pos),
             got = gradients_of(params, [&] { return net->forward(features, start); }, loss, got_pos);
  EXPECT_TRUE(close_to_largest(got_pos, want_pos));
  {  // without gradients (validation, --backend torch) one step's buffers serve: the same bytes
    torch::NoGradGuard guard;
    EXPECT_TRUE(torch::equal(net->forward(features, start), got_pos.detach()));
  }
  ASSERT_EQ(got.size(), want.size());
  const auto names = net->named_parameters().keys();
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(close_to_largest(got[i], want[i])) << names[i];
}

// MultiPath++'s layers keep libtorch's Linear parameters but do their products
// on oneDNN's sgemm, forward and backward: the same outputs and gradients (of
// the input and of every parameter) as libtorch's own Linear, on a 3-D input
// as the model's sets are.
TEST_F(Learned, MultipathMlpOnOnednnIsLibtorchsLinearForwardAndBackward) {
  torch::manual_seed(7);
  torchm::Mlp mlp(64, 64, 401);
  // One row: a data-parallel slice of one target. Its bias must not take the
  // product (a contiguous() of the expanded bias is the bias itself).
  {
    torch::NoGradGuard guard;
    const auto x1 = torch::randn({1, 64});
    const auto before = mlp->l2->bias.clone();
    const auto y = mlp->forward(x1);
    EXPECT_TRUE(torch::equal(mlp->l2->bias, before)) << "the forward wrote into the bias";
    EXPECT_TRUE(close_to_largest(y, mlp->l2->forward(torch::relu(mlp->l1->forward(x1)))));
  }
  const auto x = torch::randn({5, 6, 64}).requires_grad_(true);
  std::vector<torch::Tensor> leaves = mlp->parameters();
  leaves.push_back(x);
  torch::Tensor got_y, want_y;
  const auto got = gradients_of(leaves, [&] { return mlp->forward(x); }, sum_of_squares, got_y);
  const auto want = gradients_of(leaves, [&] { return mlp->l2->forward(torch::relu(mlp->l1->forward(x))); }, sum_of_squares, want_y);
  ASSERT_EQ(got_y.sizes(), want_y.sizes());
  EXPECT_TRUE(close_to_largest(got_y, want_y));
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(close_to_largest(got[i], want[i])) << "leaf " << i;
}

// MultiPath++'s two history LSTMs run on the LSTM's hand-written encoder: the
// final hidden state and the gradients of every weight are libtorch's LSTM
// module's, on the model's shapes (a strided slice of the target's 18
// features, 64 units). Without gradients: the same bytes as with them.
TEST_F(Learned, MultipathHistoryLstmOnTheEncoderIsLibtorchsForwardAndBackward) {
  torch::manual_seed(11);
  namespace nn = torch::nn;
  for (int layers : {1, 2}) {
    nn::LSTM lstm(nn::LSTMOptions(13, 64).batch_first(true).num_layers(layers));
    const auto target = torch::randn({7, 11, 18});
    const auto x = target.narrow(2, 0, 13);
    const std::vector<torch::Tensor> params = lstm->parameters();
    torch::Tensor got_h, want_h;
    const auto got = gradients_of(params, [&] { return torchm::lstm_last_h(lstm, x); }, sum_of_squares, got_h);
    const auto want = gradients_of(params, [&] { return std::get<0>(std::get<1>(lstm->forward(x)))[layers - 1]; }, sum_of_squares, want_h);
    ASSERT_EQ(got_h.sizes(), want_h.sizes());
    EXPECT_TRUE(close_to_largest(got_h, want_h)) << layers << " layers";
    const auto names = lstm->named_parameters().keys();
    for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(close_to_largest(got[i], want[i])) << names[i] << ", " << layers << " layers";
    torch::NoGradGuard guard;
    EXPECT_TRUE(torch::equal(torchm::lstm_last_h(lstm, x), got_h.detach()));
  }
  nn::LSTM two_way(nn::LSTMOptions(5, 8).batch_first(true).bidirectional(true));
  EXPECT_THROW(torchm::lstm_last_h(two_way, torch::randn({2, 3, 5})), Error);
  // The whole network on its own layers and on libtorch's (the training
  // benchmark's reference): the same function.
  torchm::MultipathNet net(MultipathConfig::from_json(architecture("multipath")));
  const auto& c = net->config;
  const auto target = torch::randn({3, 11, 18}), agents = torch::randn({3, c.max_agents, 16}),
             segments = torch::randn({3, c.max_segments, 31});
  const auto agent_mask = (torch::rand({3, c.max_agents}) > 0.5).to(torch::kFloat),
             segment_mask = (torch::rand({3, c.max_segments}) > 0.3).to(torch::kFloat);
  torch::NoGradGuard guard;
  const auto ours = net->forward(target, agents, agent_mask, segments, segment_mask);
  net->libtorch_layers(true);
  const auto ref = net->forward(target, agents, agent_mask, segments, segment_mask);
  EXPECT_TRUE(close_to_largest(std::get<0>(ours), std::get<0>(ref)));
  EXPECT_TRUE(close_to_largest(std::get<3>(ours), std::get<3>(ref)));
}

// --backend torch is the reference the engine is benchmarked against
// (BM_Model's "libtorch fp32"), so it runs libtorch's own modules, not
// training's hand-written passes on oneDNN: its predictions are, byte for
// byte, the LSTM stepped on nn::LSTM and MultiPath++ on libtorch's layers.
TEST_F(Learned, TheTorchBackendRunsLibtorchsOwnModules) {
  BatchReader reader(list_shards({dir_->file("val")}), 8);
  AgentBatch batch(8);
  ASSERT_TRUE(reader.next(batch));
  ModelInput in(8);
  build_model_input(batch, parse_perturbation("late_detection"), 0, in);
  const auto expect_positions = [&](const std::string& model, const std::string& w, const torch::Tensor& want, int modes) {
    const auto p = make_predictor(model, {w, Backend::kTorch});
    Prediction got(8, p->modes());
    p->predict(in, got);
    ASSERT_EQ(p->modes(), modes);
    const auto pos = want.reshape({batch.size(), modes, kFutureSteps, 2}).contiguous();
    const float* v = pos.data_ptr<float>();
    for (int s = 0; s < batch.size(); ++s)
      for (int m = 0; m < modes; ++m)
        for (int k = 0; k < kFutureSteps; ++k) {
          const std::size_t i = got.at(s, m) + k, j = ((static_cast<std::size_t>(s) * modes + m) * kFutureSteps + k) * 2;
          ASSERT_EQ(got.x[i], v[j]) << model << " slot " << s << " mode " << m << " step " << k;
          ASSERT_EQ(got.y[i], v[j + 1]) << model << " slot " << s << " mode " << m << " step " << k;
        }
  };
  torch::NoGradGuard guard;
  {
    torchm::LstmNet net(LstmConfig::from_json(architecture("lstm")));
    const std::string w = random_weights("lstm");
    torchm::load_tensors(*net, read_safetensors(w + "/lstm.safetensors"), "lstm");
    net->eval();
    const auto [feat, start] = net->inputs(in);
    expect_positions("lstm", w, net->forward_stepped(feat, start), 1);
  }
  {
    torchm::MultipathNet net(MultipathConfig::from_json(architecture("multipath")));
    const std::string w = random_weights("multipath");
    torchm::load_tensors(*net, read_safetensors(w + "/multipath.safetensors"), "multipath");
    net->libtorch_layers(true);
    net->eval();
    const auto t = torchm::multipath_tensors(in, net->config);
    const auto mean = std::get<0>(net->forward(t.target, t.agents, t.agent_mask, t.segments, t.segment_mask));
    expect_positions("multipath", w, mean, net->config.modes);
  }
}

// A data-parallel step: the gradients of slices run on threads at once, summed
// in slice order, are the whole minibatch's to float rounding, and the same
// bytes on every run.
TEST_F(Learned, SlicedBackwardIsTheWholeBatchsGradientEveryRunAlike) {
  const int64_t n = 32;
  RandomLstmCase c(3, n);
  auto& net = c.net;
  const auto &features = c.features, &start = c.start, &target = c.target;
  const auto loss = [&](int64_t b0, int64_t len) {
    const auto pos = net->forward(features.narrow(0, b0, len), start.narrow(0, b0, len));
    return (pos - target.narrow(0, b0, len)).pow(2).sum() / static_cast<double>(n);
  };
  const std::vector<torch::Tensor> params = net->parameters();
  const auto step = [&](int parts, double& value) {
    for (auto& p : params) p.mutable_grad() = torch::Tensor();
    value = torchm::sliced_backward(params, n, parts, loss);
    std::vector<torch::Tensor> g;
    for (const auto& p : params) g.push_back(p.grad().clone());
    return g;
  };
  double whole_loss = 0, loss2 = 0, loss2_again = 0, loss3 = 0;
  const auto whole = step(1, whole_loss), two = step(2, loss2), again = step(2, loss2_again), three = step(3, loss3);
  ASSERT_EQ(whole.size(), params.size());
  for (std::size_t i = 0; i < params.size(); ++i) {
    EXPECT_TRUE(close_to_largest(two[i], whole[i])) << "parameter " << i << ", 2 slices";
    EXPECT_TRUE(close_to_largest(three[i], whole[i])) << "parameter " << i << ", 3 slices";
    EXPECT_TRUE(torch::equal(two[i], again[i])) << "parameter " << i << ": two runs of 2 slices differ";
  }
  EXPECT_NEAR(loss2, whole_loss, 1e-5 * whole_loss);
  EXPECT_NEAR(loss3, whole_loss, 1e-5 * whole_loss);
  EXPECT_EQ(loss2, loss2_again);
}

// The last minibatch of an epoch can hold fewer samples than there are slices
// (a training split of 128 k + 1 targets at batch 128): the one slice's
// gradients must still be ones the optimiser can zero.
TEST_F(Learned, SlicedBackwardOfOneSampleOnTwoSlicesLeavesGradientsTheOptimiserCanZero) {
  RandomLstmCase c(4, 1);
  auto& net = c.net;
  const auto loss = [&](int64_t b0, int64_t len) {
    return (net->forward(c.features.narrow(0, b0, len), c.start.narrow(0, b0, len)) - c.target.narrow(0, b0, len)).pow(2).sum();
  };
  const std::vector<torch::Tensor> params = net->parameters();
  torch::optim::Adam opt(params, torch::optim::AdamOptions(1e-3));
  for (int step = 0; step < 2; ++step) {
    ASSERT_NO_THROW(opt.zero_grad()) << "step " << step;
    torchm::sliced_backward(params, 1, 2, loss);
    for (const auto& p : params) {
      if (p.grad().defined()) {
        EXPECT_FALSE(p.grad().is_view());
      }
    }
    opt.step();
  }
}

TEST_F(Learned, TrainingReducesTheLossAndWritesSelfDescribingWeights) {
  TrainConfig cfg = lstm_training("trained.safetensors");
  cfg.epochs = 3;
  cfg.batch_size = 32;
  cfg.learning_rate = 3e-3;
  cfg.seed = 1;
  cfg.threads = 2;
  std::vector<double> losses;
  cfg.epoch_done = [&](int, double loss, double, bool, double) { losses.push_back(loss); };
  const auto r = train_model(cfg);
  ASSERT_EQ(losses.size(), 3u);
  EXPECT_LT(losses.back(), losses.front());
  EXPECT_GT(r.best_epoch, 0);
  const auto f = read_safetensors(cfg.out);
  EXPECT_EQ(f.metadata.at(kMetaModel), "lstm");
  const auto prov = nlohmann::json::parse(f.metadata.at(kMetaProvenance));
  EXPECT_EQ(prov["seed"], 1);
  EXPECT_EQ(prov["epochs"], 3);
  // A rerun with the same arguments resumes from the checkpoint and has nothing left to do.
  losses.clear();
  const auto again = train_model(cfg);
  EXPECT_TRUE(again.resumed);
  EXPECT_TRUE(losses.empty());
  EXPECT_EQ(again.best_epoch, r.best_epoch);
  // With the weights gone the checkpoint cannot give them back (it holds the
  // last epoch, not the best): the run starts over and writes the same bytes.
  const std::string first = testing::read_file(cfg.out);
  std::filesystem::remove(cfg.out);
  const auto over = train_model(cfg);
  EXPECT_FALSE(over.resumed);
  EXPECT_EQ(losses.size(), 3u);
  ASSERT_TRUE(std::filesystem::exists(cfg.out));
  EXPECT_EQ(testing::read_file(cfg.out), first);
}

// A run that diverges (here a learning rate of 1e30: positions overflow, the
// validation minADE is not finite) improves on no epoch and writes no weights:
// train says so and fails, rather than report weights that are not there.
TEST_F(Learned, ADivergedTrainingFailsAndSaysNoWeightsWereWritten) {
  TrainConfig cfg = lstm_training("diverged.safetensors");
  cfg.epochs = 1;
  cfg.batch_size = 32;
  cfg.learning_rate = 1e30;
  cfg.seed = 1;
  cfg.threads = 2;
  double val = 0;
  cfg.epoch_done = [&](int, double, double v, bool, double) { val = v; };
  try {
    train_model(cfg);
    FAIL() << "a diverged run reported success";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("diverged.safetensors: no epoch's validation minADE was finite"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::isfinite(val)) << val;
  EXPECT_FALSE(std::filesystem::exists(cfg.out));
}

TEST_F(Learned, TrainingIsDeterministicForASeed) {
  TrainConfig cfg;
  cfg.model = "multipath";
  cfg.train = list_shards({dir_->file("train")});
  cfg.val = list_shards({dir_->file("val")});
  cfg.epochs = 1;
  cfg.batch_size = 32;
  cfg.seed = 4;
  cfg.threads = 2;
  cfg.out = dir_->file("det_a.safetensors");
  train_model(cfg);
  cfg.out = dir_->file("det_b.safetensors");
  train_model(cfg);
  const auto a = read_safetensors(dir_->file("det_a.safetensors")), b = read_safetensors(dir_->file("det_b.safetensors"));
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (const auto& [name, t] : a.tensors) EXPECT_EQ(t.data, b.tensors.at(name).data) << name;
}

// A training step that throws while the prefetch thread builds the next
// minibatch: the error reaches the caller, the prefetch job keeps what it reads
// alive until it is done (a sanitizer build sees no use after free), and the
// checkpoint of the finished epoch resumes, identified by the data's contents
// rather than its path.
TEST_F(Learned, ATrainingStepThatThrowsStopsCleanlyAndTheCheckpointResumesFromMovedData) {
  TrainConfig cfg;
  cfg.model = "multipath";  // the model whose inputs are prefetched on a second thread
  cfg.train = list_shards({dir_->file("train")});
  cfg.val = list_shards({dir_->file("val")});
  cfg.out = dir_->file("throws.safetensors");
  cfg.epochs = 2;
  cfg.batch_size = 16;
  cfg.seed = 3;
  cfg.threads = 2;
  cfg.progress = [](int epoch, int, int step, int, double, double) {
    if (epoch == 2 && step == 1) throw std::runtime_error("stop in a training step");
  };
  try {
    train_model(cfg);
    FAIL() << "the throwing step did not stop training";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "stop in a training step");
  }
  EXPECT_TRUE(std::filesystem::exists(cfg.out));  // epoch 1's weights
  // The same data under other paths resumes at epoch 2.
  for (const char* split : {"train", "val"})
    std::filesystem::copy(dir_->file(split), dir_->file(std::string("moved_") + split));
  cfg.train = list_shards({dir_->file("moved_train")});
  cfg.val = list_shards({dir_->file("moved_val")});
  cfg.progress = nullptr;
  std::vector<int> epochs;
  cfg.epoch_done = [&](int epoch, double, double, bool, double) { epochs.push_back(epoch); };
  const auto r = train_model(cfg);
  EXPECT_TRUE(r.resumed);
  EXPECT_EQ(epochs, std::vector<int>{2});
  // Other data does not resume.
  cfg.val = cfg.train;
  epochs.clear();
  EXPECT_FALSE(train_model(cfg).resumed);
  EXPECT_EQ(epochs, (std::vector<int>{1, 2}));
}

// The LSTM trains in data-parallel slices, one per core, each on one thread: it
// asks libtorch for one thread whatever --threads says (spinning OpenMP threads
// around OpenBLAS took 4x the epoch time on 400 scenes once). The check is on
// the thread count the run leaves behind, never on a clock. The slice count
// decides the bytes: the default (0) is the machine's cores, and slices running
// at once give the same bytes every run.
TEST_F(Learned, TheLstmTrainsInSlicesOnOneLibtorchThreadEachAndAllCoresIsTheDefault) {
  torch::set_num_threads(2);
  TrainConfig cfg = lstm_training("one_thread.safetensors");
  cfg.epochs = 1;
  cfg.batch_size = 16;
  cfg.threads = 2;
  train_model(cfg);
  EXPECT_EQ(torch::get_num_threads(), 1);
  const std::string cores = std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  for (const std::string& run : std::vector<std::string>{"2", "2_again", "0", cores + "_cores"}) {
    const std::string threads = run.substr(0, run.find('_'));
    const auto r = testing::run_cli("train --quiet --model lstm --epochs 2 --batch 16 --seed 2 --threads " + threads +
                                    " --data " + dir_->file("train") + " --val " + dir_->file("val") + " --out " +
                                    dir_->file("threads_" + run + ".safetensors"));
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const auto same = [&](const std::string& x, const std::string& y) {
    const auto a = read_safetensors(dir_->file("threads_" + x + ".safetensors"));
    const auto b = read_safetensors(dir_->file("threads_" + y + ".safetensors"));
    for (const auto& [name, t] : a.tensors) EXPECT_EQ(t.data, b.tensors.at(name).data) << x << " vs " << y << ": " << name;
  };
  same("2", "2_again");
  same("0", cores + "_cores");
}

// How many of a running program's threads are runnable at once (state R in
// /proc: running or waiting for a core, so another test's load does not lower
// it), sampled every 10 ms until the program ends; returns the median sample.
int median_runnable_threads(const std::vector<std::string>& args, int* exit_code) {
  std::vector<char*> argv;
  std::string cli = TRAJROBUST_CLI_PATH;
  argv.push_back(cli.data());
  std::vector<std::string> copy = args;
  for (auto& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return -1;
  std::vector<int> samples;
  int status = 0;
  const std::string tasks = "/proc/" + std::to_string(pid) + "/task";
  while (waitpid(pid, &status, WNOHANG) == 0) {
    int runnable = 0;
    std::error_code ec;
    for (const auto& t : std::filesystem::directory_iterator(tasks, ec)) {
      std::ifstream f(t.path() / "stat");
      std::string stat((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
      const auto close = stat.rfind(')');
      if (close != std::string::npos && close + 2 < stat.size() && stat[close + 2] == 'R') ++runnable;
    }
    samples.push_back(runnable);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (samples.empty()) return -1;
  std::nth_element(samples.begin(), samples.begin() + samples.size() / 2, samples.end());
  return samples[samples.size() / 2];
}

// reproduce trains on 2 threads (TrainConfig::threads), train on the default:
// for the LSTM both must leave the cores to OpenBLAS's two threads. Before the
// fix, libtorch's OpenMP threads spun beside them and three threads were
// runnable most of the time on two cores (the epoch took 4x longer). Counted
// in threads, never timed. Beyond 2 cores train's default is more threads
// than reproduce's 2, so reproduce's median must not exceed train's; on 2 cores
// both runs are one configuration, each median reads 1 or 2 by chance, and
// only the bound of the two cores applies.
TEST_F(Learned, TheLstmStepOfReproduceKeepsAsFewThreadsRunnableAsTrain) {
  std::map<std::string, int> median;
  for (const std::string threads : {"2", "0"}) {
    int exit_code = -1;
    median[threads] = median_runnable_threads(
        {"train", "--quiet", "--model", "lstm", "--epochs", "3", "--batch", "16", "--seed", "2", "--threads", threads,
         "--data", dir_->file("train"), "--val", dir_->file("val"), "--out", dir_->file("runnable_" + threads + ".safetensors")},
        &exit_code);
    ASSERT_EQ(exit_code, 0) << "--threads " << threads;
  }
  std::printf("median runnable threads: %d at reproduce's --threads 2, %d at train's default\n", median["2"], median["0"]);
  if (std::thread::hardware_concurrency() > 2) {
    EXPECT_LE(median["2"], median["0"]);
  }
  EXPECT_LE(median["2"], 2);
}

TEST_F(Learned, AugmentedTrainingRecordsItsPerturbation) {
  TrainConfig cfg = lstm_training("aug.safetensors");
  cfg.epochs = 1;
  cfg.batch_size = 64;
  cfg.augment = parse_perturbation_list("late_detection");
  cfg.augment_ratio = 0.5;
  train_model(cfg);
  const auto prov = nlohmann::json::parse(read_safetensors(cfg.out).metadata.at(kMetaProvenance));
  EXPECT_EQ(prov["augment"][0], "late_detection");
  EXPECT_DOUBLE_EQ(prov["augment_ratio"].get<double>(), 0.5);
}

}  // namespace
}  // namespace trajrobust
