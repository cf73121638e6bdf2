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
