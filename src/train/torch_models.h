// The learned models as libtorch modules: what `trajrobust train` trains and
// `--backend torch` runs. Parameter names are the safetensors tensor names the
// engine's own implementations (src/models/) load.
#pragma once

#include <torch/torch.h>

#include <functional>

#include "trajrobust/model_config.h"
#include "trajrobust/safetensors.h"

namespace trajrobust {
class ModelInput;
}

namespace trajrobust::torchm {

// LSTM encoder-decoder (the study's LSTM): 3 x 128 encoder over the 11 history
// steps; a 3 x 128 decoder started from the encoder's state that produces each
// of the 80 future positions from the previous one.
struct LstmNetImpl : torch::nn::Module {
  explicit LstmNetImpl(const LstmConfig& c);
  // features [B, 11, 13], start [B, 2] (scaled agent-frame position) -> positions [B, 80, 2] in metres.
  // The decoder's 80 steps are one autograd node with a hand-written backward.
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& start);
  // The same function with libtorch's own LSTM stepped 80 times: forward()'s
  // exactness reference, the training benchmark's, and --backend torch's.
  torch::Tensor forward_stepped(const torch::Tensor& features, const torch::Tensor& start);
  // (features, start) of a minibatch, ready for forward().
  std::pair<torch::Tensor, torch::Tensor> inputs(const ModelInput& in) const;
  LstmConfig config;
  torch::nn::LSTM encoder{nullptr}, decoder{nullptr};
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(LstmNet);

// The final hidden state [B, H] of `lstm`'s last layer over x [B, T, in], on
// the LSTM's hand-written encoder (oneDNN's sgemm and the cell kernel; a
// backward to the weights while gradients are on) instead of libtorch's module,
// whose products run on OpenBLAS. The same numbers to rounding. Throws Error
// unless `lstm` is batch-first, one-way, with biases, no projection, no dropout.
torch::Tensor lstm_last_h(const torch::nn::LSTM& lstm, const torch::Tensor& x);

// MotionCNN: a residual CNN over the 224 x 224 x 25 raster; a head of
// modes x 80 x 2 positions (agent frame, in units of output_scale metres) and
// modes confidence logits.
struct ResBlockImpl : torch::nn::Module {
  ResBlockImpl(int in, int out, int stride);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d c1{nullptr}, c2{nullptr}, sc{nullptr};
  torch::nn::BatchNorm2d b1{nullptr}, b2{nullptr}, bs{nullptr};
};
TORCH_MODULE(ResBlock);

struct MotionCnnNetImpl : torch::nn::Module {
  explicit MotionCnnNetImpl(const MotionCnnConfig& c);
  // Rasters [B, 25, 224, 224] -> (positions [B, modes, 80, 2] in metres, logits
  // [B, modes]). The convolutions' weights are kept channels-last, as images()
  // lays out the rasters, so libtorch runs them on oneDNN (faster than NCHW:
  // `BM_TrainEpoch/motioncnn` compares the two, docs/benchmarks.md).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& images);
  // The same network with the stem on the rasters' patches (patches()): it
  // reads only each channel's touched rectangle (kernels::patch_conv, with
  // its weight gradient), where forward() convolves all 25 x 224 x 224
  // floats. The same numbers to rounding; what training runs on the CPU.
  std::pair<torch::Tensor, torch::Tensor> forward_patches(const torch::Tensor& patches, const torch::Tensor& blocks);
  // The stem's sparse input of a minibatch, ready for forward_patches():
  // each target's raster through to_patches (an unobserved target's has no
  // patches) into its own raster::kFloats of one tensor [B * kFloats], of
  // which only the patches are written, and the blocks [B, 25, 3]
  // (kernels::PatchBlock, offsets into that tensor).
  std::pair<torch::Tensor, torch::Tensor> patches(const ModelInput& in) const;
  // Rasters of a minibatch, ready for forward(): [B, 25, 224, 224] in
  // channels-last memory (each pixel's 25 channels side by side), or (false)
  // in NCHW, the canvas's own planar layout (the training benchmark's reference).
  torch::Tensor images(const ModelInput& in, bool channels_last = true) const;
  // The convolutions' weights to channels-last again (after a load replaced
  // them), or (false) to NCHW: libtorch's default layout, the training
  // benchmark's reference.
  void channels_last(bool on = true);
  // Everything after the stem's convolution.
  std::pair<torch::Tensor, torch::Tensor> trunk(const torch::Tensor& stem);
  MotionCnnConfig config;
  torch::nn::Conv2d stem_conv{nullptr};
  torch::nn::BatchNorm2d stem_bn{nullptr};
  std::vector<ResBlock> blocks;
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(MotionCnnNet);

// MultiPath++: context-gated encoders of the target's history (an LSTM over
// states, an LSTM over their changes, multi-context gating over the steps), of
// the other agents and of the nearest road segments; learned anchors decoded by
// multi-context gating into modes of 80 Gaussian steps and a probability. With
// several decoders (multipath_ens), learned queries aggregate their mode
// embeddings by multi-head attention.
struct MlpImpl : torch::nn::Module {
  MlpImpl(int in, int hidden, int out);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear l1{nullptr}, l2{nullptr};
  bool libtorch_layers = false;  // MultipathNetImpl::libtorch_layers
};
TORCH_MODULE(Mlp);

struct McgImpl : torch::nn::Module {
  McgImpl(int dim, int blocks);
  // set [B, N, D], mask [B, N], context [B, D] -> (set, context)
  std::pair<torch::Tensor, torch::Tensor> forward(torch::Tensor set, const torch::Tensor& mask, torch::Tensor context);
  std::vector<Mlp> set_mlp, ctx_mlp;
};
TORCH_MODULE(Mcg);

struct MultipathNetImpl : torch::nn::Module {
  explicit MultipathNetImpl(const MultipathConfig& c);
  // target [B, 11, 18], agents [B, A, 16] + mask [B, A], segments [B, S, 31] + mask [B, S]
  // -> (means [B, M, 80, 2] metres, log sigmas [B, M, 80, 2], rho [B, M, 80], logits [B, M])
  std::tuple<torch::Tensor, torch::Tensor, torch::Tensor, torch::Tensor> forward(
      const torch::Tensor& target, const torch::Tensor& agents, const torch::Tensor& agent_mask,
      const torch::Tensor& segments, const torch::Tensor& segment_mask);
  // (true) The same function on libtorch's own Linear and LSTM modules, whose
  // products run on OpenBLAS, instead of oneDNN's sgemm and the hand-written
  // LSTM encoder: the training benchmark's reference (TrainConfig::libtorch_defaults).
  void libtorch_layers(bool on);
  MultipathConfig config;
  bool libtorch_layers_ = false;
  torch::nn::LSTM state_lstm{nullptr}, diff_lstm{nullptr};
  torch::nn::Linear step_proj{nullptr}, agent_proj{nullptr}, road_proj{nullptr};
  Mcg step_mcg{nullptr}, agent_mcg{nullptr}, road_mcg{nullptr};
  Mlp target_mlp{nullptr}, context_mlp{nullptr};
  std::vector<torch::Tensor> anchors;
  std::vector<Mcg> decoder_mcg;
  torch::Tensor queries;
  torch::nn::MultiheadAttention attention{nullptr};
  Mlp head{nullptr};
};
TORCH_MODULE(MultipathNet);

// A data-parallel backward pass: the gradients of a loss that is a sum over n
// targets, into the parameters' .grad. `slice_loss(b0, len)` returns the loss of
// targets [b0, b0 + len); the n targets run as `parts` slices, one thread each,
// and the slices' gradients are summed in slice order, so the bytes depend on
// `parts` and never on which thread ran a slice. parts <= 1: one backward on the
// whole. Returns the loss.
double sliced_backward(const std::vector<torch::Tensor>& params, int64_t n, int parts,
                       const std::function<torch::Tensor(int64_t b0, int64_t len)>& slice_loss);

// Module parameters and buffers <-> safetensors tensors (F32, same names).
TensorFile to_tensors(torch::nn::Module& m);
void load_tensors(torch::nn::Module& m, const TensorFile& f, const std::string& where);

}  // namespace trajrobust::torchm

namespace trajrobust::torchm {

// A minibatch of MultiPath++ inputs as tensors.
struct MultipathTensors {
  torch::Tensor target, agents, agent_mask, segments, segment_mask;
};
MultipathTensors multipath_tensors(const ModelInput& in, const MultipathConfig& c);

}  // namespace trajrobust::torchm
