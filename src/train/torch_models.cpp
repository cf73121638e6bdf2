#include "src/train/torch_models.h"

#include <cstring>

#include "trajrobust/error.h"
#include "trajrobust/types.h"

namespace trajrobust::torchm {

LstmNetImpl::LstmNetImpl(const LstmConfig& c) : config(c) {
  encoder = register_module(
      "encoder", torch::nn::LSTM(torch::nn::LSTMOptions(c.features, c.hidden).num_layers(c.layers).batch_first(true)));
  decoder = register_module("decoder", torch::nn::LSTM(torch::nn::LSTMOptions(2, c.hidden).num_layers(c.layers).batch_first(true)));
  head = register_module("head", torch::nn::Linear(c.hidden, 2));
}

torch::Tensor LstmNetImpl::forward(const torch::Tensor& features, const torch::Tensor& start) {
  auto [enc_out, state] = encoder->forward(features);
  (void)enc_out;
  torch::Tensor p = start;  // [B, 2], scaled
  std::vector<torch::Tensor> steps;
  steps.reserve(kFutureSteps);
  auto s = state;
  for (int k = 0; k < kFutureSteps; ++k) {
    auto [out, next] = decoder->forward(p.unsqueeze(1), s);
    s = next;
    p = p + head->forward(out.squeeze(1));
    steps.push_back(p);
  }
  return torch::stack(steps, 1) / config.position_scale;
}

ResBlockImpl::ResBlockImpl(int in, int out, int stride) {
  namespace nn = torch::nn;
  c1 = register_module("c1", nn::Conv2d(nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false)));
  b1 = register_module("b1", nn::BatchNorm2d(out));
  c2 = register_module("c2", nn::Conv2d(nn::Conv2dOptions(out, out, 3).padding(1).bias(false)));
  b2 = register_module("b2", nn::BatchNorm2d(out));
  if (stride != 1 || in != out) {
    sc = register_module("sc", nn::Conv2d(nn::Conv2dOptions(in, out, 1).stride(stride).bias(false)));
    bs = register_module("bs", nn::BatchNorm2d(out));
  }
}

torch::Tensor ResBlockImpl::forward(const torch::Tensor& x) {
  auto y = torch::relu(b1(c1(x)));
  y = b2(c2(y));
  return torch::relu(y + (sc ? bs(sc(x)) : x));
}

MotionCnnNetImpl::MotionCnnNetImpl(const MotionCnnConfig& c) : config(c) {
  namespace nn = torch::nn;
  stem_conv = register_module(
      "stem_conv", nn::Conv2d(nn::Conv2dOptions(25, c.stem_channels, c.stem_kernel).stride(c.stem_stride).bias(false)));
  stem_bn = register_module("stem_bn", nn::BatchNorm2d(c.stem_channels));
  int in = c.stem_channels;
  for (std::size_t i = 0; i < c.stages.size(); ++i)
    for (int j = 0; j < c.stages[i].blocks; ++j) {
      const int stride = j == 0 ? c.stages[i].stride : 1;
      blocks.push_back(register_module("s" + std::to_string(i) + "b" + std::to_string(j), ResBlock(in, c.stages[i].channels, stride)));
      in = c.stages[i].channels;
    }
  head = register_module("head", nn::Linear(in, c.head_outputs()));
}

std::pair<torch::Tensor, torch::Tensor> MotionCnnNetImpl::forward(const torch::Tensor& raster) {
  auto x = torch::relu(stem_bn(stem_conv(raster)));
  for (auto& b : blocks) x = b->forward(x);
  x = x.mean({2, 3});
  const auto out = head->forward(x);
  const int64_t B = raster.size(0), M = config.modes;
  auto pos = out.narrow(1, 0, M * kFutureSteps * 2).reshape({B, M, kFutureSteps, 2}) * config.output_scale;
  auto logits = out.narrow(1, M * kFutureSteps * 2, M);
  return {pos, logits};
}

TensorFile to_tensors(torch::nn::Module& m) {
  TensorFile f;
  auto add = [&](const std::string& name, const torch::Tensor& t) {
    const auto c = t.detach().to(torch::kCPU, torch::kFloat32).contiguous();
    Tensor out;
    out.shape.assign(c.sizes().begin(), c.sizes().end());
    out.data.resize(static_cast<std::size_t>(c.numel()) * sizeof(float));
    std::memcpy(out.data.data(), c.data_ptr<float>(), out.data.size());
    f.tensors[name] = std::move(out);
  };
  for (const auto& p : m.named_parameters()) add(p.key(), p.value());
  for (const auto& b : m.named_buffers())
    if (b.value().scalar_type() == torch::kFloat32) add(b.key(), b.value());
  return f;
}

void load_tensors(torch::nn::Module& m, const TensorFile& f, const std::string& where) {
  std::map<std::string, TensorSpec> expected;
  std::vector<std::pair<std::string, torch::Tensor>> targets;
  for (const auto& p : m.named_parameters()) targets.emplace_back(p.key(), p.value());
  for (const auto& b : m.named_buffers())
    if (b.value().scalar_type() == torch::kFloat32) targets.emplace_back(b.key(), b.value());
  for (const auto& [name, t] : targets) expected[name] = {"F32", std::vector<int64_t>(t.sizes().begin(), t.sizes().end())};
  check_tensors(f, expected, where);
  torch::NoGradGuard guard;
  for (auto& [name, t] : targets) {
    const Tensor& src = f.tensors.at(name);
    auto view = torch::from_blob(const_cast<float*>(src.f32_data()), t.sizes(), torch::kFloat32);
    t.copy_(view);
  }
}

}  // namespace trajrobust::torchm
