// The learned models as libtorch modules: what `trajrobust train` trains and
// `--backend torch` runs. Parameter names are the safetensors tensor names the
// engine's own implementations (src/models/) load.
#pragma once

#include <torch/torch.h>

#include "trajrobust/model_config.h"
#include "trajrobust/safetensors.h"

namespace trajrobust::torchm {

// LSTM encoder-decoder (the study's LSTM): 3 x 128 encoder over the 11 history
// steps; a 3 x 128 decoder started from the encoder's state that produces each
// of the 80 future positions from the previous one.
struct LstmNetImpl : torch::nn::Module {
  explicit LstmNetImpl(const LstmConfig& c);
  // features [B, 11, 13], start [B, 2] (scaled agent-frame position) -> positions [B, 80, 2] in metres
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& start);
  LstmConfig config;
  torch::nn::LSTM encoder{nullptr}, decoder{nullptr};
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(LstmNet);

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
  // raster [B, 25, 224, 224] -> (positions [B, modes, 80, 2] in metres, logits [B, modes])
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& raster);
  MotionCnnConfig config;
  torch::nn::Conv2d stem_conv{nullptr};
  torch::nn::BatchNorm2d stem_bn{nullptr};
  std::vector<ResBlock> blocks;
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(MotionCnnNet);

// Module parameters and buffers <-> safetensors tensors (F32, same names).
TensorFile to_tensors(torch::nn::Module& m);
void load_tensors(torch::nn::Module& m, const TensorFile& f, const std::string& where);

}  // namespace trajrobust::torchm
