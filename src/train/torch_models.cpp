#include "src/train/torch_models.h"

#include <ATen/Parallel.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>
#include <utility>

#include "kernels/kernels.h"
#include "src/train/sgemm.h"
#include "trajrobust/error.h"
#include "trajrobust/features.h"
#include "trajrobust/rasterizer.h"
#include "trajrobust/types.h"

namespace trajrobust::torchm {

LstmNetImpl::LstmNetImpl(const LstmConfig& c) : config(c) {
  encoder = register_module(
      "encoder", torch::nn::LSTM(torch::nn::LSTMOptions(c.num_features(), c.hidden).num_layers(c.layers).batch_first(true)));
  decoder = register_module("decoder", torch::nn::LSTM(torch::nn::LSTMOptions(2, c.hidden).num_layers(c.layers).batch_first(true)));
  head = register_module("head", torch::nn::Linear(c.hidden, 2));
}

namespace {

// The decoder's 80 steps as one autograd node with a hand-written backward
// through time. libtorch's own LSTM, stepped 80 times, makes per step and layer
// two matrix products forward and four backward, each weight gradient a product
// over one minibatch's targets only, plus a dozen autograd nodes. Here each
// layer's [input | h] meets its [W_ih | W_hh] in one product each way, and the
// weight gradients are one product per layer over all 80 steps at the end.
// Those products run on oneDNN's sgemm (sgemm.h), on the slice's thread, and
// each step's gate arithmetic is one kernel each way (kernels.h:
// lstm_train_cell, lstm_train_cell_backward) instead of a dozen libtorch operations.
// Inputs: the start position, the encoder's (h, c) [layers, B, H], and per layer
// weight_ih, weight_hh, bias_ih, bias_hh, then the head's weight and bias.
// Output: positions [B, 80, 2] (scaled), each the last plus the head's step.
struct LstmDecoderFn : torch::autograd::Function<LstmDecoderFn> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& start, const torch::Tensor& h0,
                               const torch::Tensor& c0, at::TensorList w) {
    std::vector<torch::Tensor> saved;
    auto positions = decode(start, h0, c0, w, &saved);
    ctx->save_for_backward(saved);
    return positions;
  }

  // The forward pass. With `saved` (training), every step's [x | h_prev], gate
  // activations (i, f, g, o), c, tanh(c) and h are kept for the backward, after
  // c0, the head's weight and each layer's weights side by side: 80 steps'
  // worth. Without it (inference: validation, --backend torch) one step's
  // buffers are reused.
  static torch::Tensor decode(const torch::Tensor& start, const torch::Tensor& h0, const torch::Tensor& c0, at::TensorList w,
                              std::vector<torch::Tensor>* saved) {
    const int L = static_cast<int>(h0.size(0));
    const int64_t B = start.size(0), H = h0.size(2), T = kFutureSteps, slots = saved ? T : 1;
    const auto& cell_kernels = kernels::kernels();
    const torch::Tensor c0c = c0.contiguous();  // the cell kernels read rows of H floats
    const torch::Tensor head_w = w[4 * L], head_b = w[4 * L + 1];
    std::vector<torch::Tensor> wc(L), bias(L), xh(L), act(L), cell(L), tanh_c(L), hid(L);
    for (int l = 0; l < L; ++l) {
      wc[l] = torch::cat({w[4 * l], w[4 * l + 1]}, 1);  // [4H, in + H]
      bias[l] = w[4 * l + 2] + w[4 * l + 3];
      xh[l] = torch::empty({slots, B, w[4 * l].size(1) + H});
      act[l] = torch::empty({slots, B, 4 * H});
      cell[l] = torch::empty({slots, B, H});
      tanh_c[l] = torch::empty({slots, B, H});
      hid[l] = torch::empty({slots, B, H});
    }
    auto positions = torch::empty({B, T, 2});
    torch::Tensor p = start;
    std::vector<torch::Tensor> h(L), c(L);
    for (int l = 0; l < L; ++l) {
      h[l] = h0[l];
      c[l] = c0c[l];
    }
    for (int64_t k = 0; k < T; ++k) {
      torch::Tensor x = p;
      const int64_t at = saved ? k : 0;  // one slot: each step overwrites the last (c in place, element-wise)
      for (int l = 0; l < L; ++l) {
        const int64_t in = x.size(1);
        torch::Tensor xh_k = xh[l][at], a = act[l][at], c_k = cell[l][at], tc = tanh_c[l][at], h_k = hid[l][at];
        torch::Tensor x_part = xh_k.narrow(1, 0, in), h_part = xh_k.narrow(1, in, H);
        x_part.copy_(x);
        h_part.copy_(h[l]);
        a.copy_(bias[l].expand_as(a));
        sgemm(xh_k, false, wc[l], true, a, true);
        cell_kernels.lstm_train_cell(a.data_ptr<float>(), c[l].data_ptr<float>(), c_k.data_ptr<float>(), tc.data_ptr<float>(),
                                     h_k.data_ptr<float>(), static_cast<int>(H), static_cast<int>(B));
        c[l] = c_k;
        h[l] = h_k;
        x = h_k;
      }
      p = torch::addmm(head_b, x, head_w.t()).add_(p);
      positions.select(1, k).copy_(p);
    }
    if (saved) {
      *saved = {c0c, head_w};
      for (int l = 0; l < L; ++l) saved->insert(saved->end(), {wc[l], xh[l], act[l], cell[l], tanh_c[l], hid[l]});
    }
    return positions;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grad) {
    const auto s = ctx->get_saved_variables();
    const torch::Tensor c0 = s[0], head_w = s[1];
    const int L = static_cast<int>(c0.size(0));
    const auto saved = [&](int l, int i) { return s[2 + 6 * static_cast<std::size_t>(l) + static_cast<std::size_t>(i)]; };
    const torch::Tensor d_pos = grad[0].contiguous();  // [B, T, 2]
    const int64_t B = d_pos.size(0), T = d_pos.size(1), H = c0.size(2);
    const auto& cell_kernels = kernels::kernels();
    std::vector<torch::Tensor> d_gates(L), dh(L), dc(L);
    for (int l = 0; l < L; ++l) {
      d_gates[l] = torch::empty({T, B, 4 * H});
      dh[l] = torch::zeros({B, H});
      dc[l] = torch::zeros({B, H});
    }
    torch::Tensor d_step = torch::empty({T, B, 2});  // the gradient of each step's head output
    torch::Tensor carry = torch::zeros({B, 2});       // of the position before the step
    for (int64_t k = T - 1; k >= 0; --k) {
      const torch::Tensor dp = d_pos.select(1, k) + carry;
      d_step[k].copy_(dp);
      dh[L - 1].addmm_(dp, head_w);
      for (int l = L - 1; l >= 0; --l) {
        const torch::Tensor a = saved(l, 2)[k], tc = saved(l, 4)[k];
        const torch::Tensor c_prev = k > 0 ? saved(l, 3)[k - 1] : c0[l];
        const torch::Tensor dg = d_gates[l][k];
        // dc[l] becomes c_prev's gradient in place.
        cell_kernels.lstm_train_cell_backward(a.data_ptr<float>(), tc.data_ptr<float>(), c_prev.data_ptr<float>(),
                                              dh[l].data_ptr<float>(), static_cast<std::size_t>(dh[l].stride(0)),
                                              dc[l].data_ptr<float>(), dg.data_ptr<float>(), dc[l].data_ptr<float>(),
                                              static_cast<int>(H), static_cast<int>(B));
        const torch::Tensor wc = saved(l, 0);
        const int64_t in = wc.size(1) - H;
        const torch::Tensor dxh = torch::empty({B, in + H});
        sgemm(dg, false, wc, false, dxh, false);
        dh[l] = dxh.narrow(1, in, H);
        if (l > 0)
          dh[l - 1] = dh[l - 1] + dxh.narrow(1, 0, in);
        else
          carry = dp + dxh.narrow(1, 0, in);
      }
    }
    torch::autograd::variable_list out = {carry, torch::stack(dh), torch::stack(dc)};
    for (int l = 0; l < L; ++l) {
      const torch::Tensor wc = saved(l, 0);
      const int64_t in = wc.size(1) - H;
      const torch::Tensor dg = d_gates[l].view({T * B, 4 * H});
      const torch::Tensor dw = torch::empty({4 * H, in + H});
      sgemm(dg, true, saved(l, 1).view({T * B, in + H}), false, dw, false);
      const torch::Tensor db = dg.sum(0);
      out.insert(out.end(), {dw.narrow(1, 0, in).contiguous(), dw.narrow(1, in, H).contiguous(), db, db.clone()});
    }
    const torch::Tensor ds = d_step.view({T * B, 2});
    out.push_back(torch::mm(ds.t(), saved(L - 1, 5).view({T * B, H})));
    out.push_back(ds.sum(0));
    return out;
  }
};

// The encoder's history steps and layers as one autograd node, built as the
// decoder is: per layer all steps' input products in one sgemm, then per step
// the recurrent product and the cell kernel; backward through time the same
// way, each weight's gradient one product over all steps. It is libtorch's
// LSTM (zero initial state, gate order i, f, g, o) to float rounding, whose
// products went to the environment's OpenBLAS.
// Inputs: features [B, T, in] (no gradient), then per layer weight_ih,
// weight_hh, bias_ih, bias_hh. Outputs: h_n and c_n [layers, B, H].
struct LstmEncoderFn : torch::autograd::Function<LstmEncoderFn> {
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& features,
                                                at::TensorList w) {
    std::vector<torch::Tensor> saved;
    auto out = encode(features, w, &saved);
    ctx->save_for_backward(saved);
    return out;
  }

  // With `saved` (training), each layer's input, pre-activations turned
  // activations, c, tanh(c) and h over all steps, and its two weights.
  static torch::autograd::variable_list encode(const torch::Tensor& features, at::TensorList w,
                                               std::vector<torch::Tensor>* saved) {
    const auto& cell_kernels = kernels::kernels();
    const int L = static_cast<int>(w.size() / 4);
    const int64_t B = features.size(0), T = features.size(1), H = w[1].size(1);
    torch::Tensor x = features.transpose(0, 1).contiguous();  // [T, B, in]: each step's rows side by side
    torch::Tensor h_n = torch::empty({L, B, H}), c_n = torch::empty({L, B, H});
    for (int l = 0; l < L; ++l) {
      const torch::Tensor w_ih = w[4 * l].contiguous(), w_hh = w[4 * l + 1].contiguous();
      const int64_t in = x.size(2);
      torch::Tensor act = torch::empty({T * B, 4 * H});
      act.copy_((w[4 * l + 2] + w[4 * l + 3]).expand({T * B, 4 * H}));
      sgemm(x.view({T * B, in}), false, w_ih, true, act, true);
      act = act.view({T, B, 4 * H});
      torch::Tensor cs = torch::empty({T, B, H}), tcs = torch::empty({T, B, H}), hs = torch::empty({T, B, H});
      const torch::Tensor zero = torch::zeros({B, H});
      for (int64_t t = 0; t < T; ++t) {
        const torch::Tensor a = act[t];
        if (t > 0) sgemm(hs[t - 1], false, w_hh, true, a, true);  // h_{-1} = 0
        cell_kernels.lstm_train_cell(a.data_ptr<float>(), (t > 0 ? cs[t - 1] : zero).data_ptr<float>(), cs[t].data_ptr<float>(),
                                     tcs[t].data_ptr<float>(), hs[t].data_ptr<float>(), static_cast<int>(H), static_cast<int>(B));
      }
      h_n[l].copy_(hs[T - 1]);
      c_n[l].copy_(cs[T - 1]);
      if (saved) saved->insert(saved->end(), {x, act, cs, tcs, hs, w_ih, w_hh});
      x = hs;
    }
    return {h_n, c_n};
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grad) {
    const auto& cell_kernels = kernels::kernels();
    const auto s = ctx->get_saved_variables();
    const int L = static_cast<int>(s.size() / 7);
    const auto saved = [&](int l, int i) { return s[7 * static_cast<std::size_t>(l) + static_cast<std::size_t>(i)]; };
    const torch::Tensor& hs0 = saved(0, 4);
    const int64_t T = hs0.size(0), B = hs0.size(1), H = hs0.size(2);
    const auto or_zero = [&](const torch::Tensor& g) { return g.defined() ? g.contiguous() : torch::zeros({L, B, H}); };
    const torch::Tensor dh_n = or_zero(grad[0]), dc_n = or_zero(grad[1]);
    std::vector<torch::Tensor> dw(4 * static_cast<std::size_t>(L));
    torch::Tensor d_above;  // [T, B, H]: the gradient of this layer's h from the layer above's input
    const torch::Tensor zero = torch::zeros({B, H});
    for (int l = L - 1; l >= 0; --l) {
      const torch::Tensor x = saved(l, 0), act = saved(l, 1), cs = saved(l, 2), tcs = saved(l, 3), hs = saved(l, 4);
      const torch::Tensor w_ih = saved(l, 5), w_hh = saved(l, 6);
      const int64_t in = x.size(2);
      const torch::Tensor d_act = torch::empty({T, B, 4 * H});
      torch::Tensor dh = dh_n[l].clone(), dc = dc_n[l].clone();
      for (int64_t t = T - 1; t >= 0; --t) {
        const torch::Tensor dh_t = d_above.defined() ? dh + d_above[t] : dh;
        const torch::Tensor d = d_act[t];
        cell_kernels.lstm_train_cell_backward(act[t].data_ptr<float>(), tcs[t].data_ptr<float>(),
                                              (t > 0 ? cs[t - 1] : zero).data_ptr<float>(), dh_t.data_ptr<float>(),
                                              static_cast<std::size_t>(H), dc.data_ptr<float>(), d.data_ptr<float>(),
                                              dc.data_ptr<float>(), static_cast<int>(H), static_cast<int>(B));
        if (t > 0) {
          dh = torch::empty({B, H});
          sgemm(d, false, w_hh, false, dh, false);
        }
      }
      const torch::Tensor d2 = d_act.view({T * B, 4 * H});
      torch::Tensor dw_ih = torch::empty({4 * H, in}), dw_hh = torch::zeros({4 * H, H});
      sgemm(d2, true, x.view({T * B, in}), false, dw_ih, false);
      if (T > 1) sgemm(d_act.narrow(0, 1, T - 1).view({(T - 1) * B, 4 * H}), true, hs.narrow(0, 0, T - 1).view({(T - 1) * B, H}), false, dw_hh, false);
      const torch::Tensor db = d2.sum(0);
      dw[4 * static_cast<std::size_t>(l)] = dw_ih;
      dw[4 * static_cast<std::size_t>(l) + 1] = dw_hh;
      dw[4 * static_cast<std::size_t>(l) + 2] = db;
      dw[4 * static_cast<std::size_t>(l) + 3] = db.clone();
      if (l > 0) {
        d_above = torch::empty({T, B, in});
        sgemm(d2, false, w_ih, false, d_above.view({T * B, in}), false);
      }
    }
    torch::autograd::variable_list out = {torch::Tensor()};  // the features need none
    out.insert(out.end(), dw.begin(), dw.end());
    return out;
  }
};

// An LSTM's parameters in the order the hand-written encoder and decoder read
// them: per layer, weight_ih, weight_hh, bias_ih, bias_hh.
std::vector<torch::Tensor> lstm_weights(const torch::nn::LSTM& lstm, int layers) {
  const auto params = lstm->named_parameters();
  std::vector<torch::Tensor> w;
  for (int l = 0; l < layers; ++l)
    for (const char* name : {"weight_ih_l", "weight_hh_l", "bias_ih_l", "bias_hh_l"}) w.push_back(params[name + std::to_string(l)]);
  return w;
}

}  // namespace

torch::Tensor lstm_last_h(const torch::nn::LSTM& lstm, const torch::Tensor& x) {
  const auto& o = lstm->options;
  if (!o.batch_first() || o.bidirectional() || !o.bias() || o.proj_size() != 0 || o.dropout() != 0)
    throw Error("lstm_last_h: only a batch-first, one-way LSTM with biases and no projection or dropout");
  const int layers = static_cast<int>(o.num_layers());
  const auto w = lstm_weights(lstm, layers);
  const auto state = torch::GradMode::is_enabled() ? LstmEncoderFn::apply(x, at::TensorList(w)) : LstmEncoderFn::encode(x, w, nullptr);
  return state[0][layers - 1];
}

torch::Tensor LstmNetImpl::forward(const torch::Tensor& features, const torch::Tensor& start) {
  const auto we = lstm_weights(encoder, config.layers);
  const auto state = torch::GradMode::is_enabled() ? LstmEncoderFn::apply(features, at::TensorList(we))
                                                   : LstmEncoderFn::encode(features, we, nullptr);
  auto w = lstm_weights(decoder, config.layers);
  w.push_back(head->weight);
  w.push_back(head->bias);
  const torch::Tensor &h0 = state[0], &c0 = state[1];
  const auto pos = torch::GradMode::is_enabled() ? LstmDecoderFn::apply(start, h0, c0, at::TensorList(w))
                                                 : LstmDecoderFn::decode(start, h0, c0, w, nullptr);
  return pos / config.position_scale;
}

torch::Tensor LstmNetImpl::forward_stepped(const torch::Tensor& features, const torch::Tensor& start) {
  auto [enc_out, state] = encoder->forward(features);
  (void)enc_out;
  torch::Tensor p = start;
  std::vector<torch::Tensor> steps;
  steps.reserve(kFutureSteps);
  for (int k = 0; k < kFutureSteps; ++k) {
    auto [out, next] = decoder->forward(p.unsqueeze(1), state);
    state = next;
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
      "stem_conv", nn::Conv2d(nn::Conv2dOptions(raster::kChannels, c.stem_channels, c.stem_kernel).stride(c.stem_stride).bias(false)));
  stem_bn = register_module("stem_bn", nn::BatchNorm2d(c.stem_channels));
  int in = c.stem_channels;
  for (std::size_t i = 0; i < c.stages.size(); ++i)
    for (int j = 0; j < c.stages[i].blocks; ++j) {
      const int stride = j == 0 ? c.stages[i].stride : 1;
      blocks.push_back(register_module("s" + std::to_string(i) + "b" + std::to_string(j), ResBlock(in, c.stages[i].channels, stride)));
      in = c.stages[i].channels;
    }
  head = register_module("head", nn::Linear(in, c.head_outputs()));
  channels_last();
}

void MotionCnnNetImpl::channels_last(bool on) {
  torch::NoGradGuard guard;
  for (auto& p : parameters())
    if (p.dim() == 4) p.set_data(p.data().contiguous(on ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous));
}

namespace {

// Which threads rasterise a minibatch's targets: TBB's (images(), the NCHW
// reference's and the torch backend's path) or libtorch's own OpenMP pool
// (patches(), whose steps would otherwise share the two cores with TBB's).
enum class RasterThreads { tbb, openmp };

// Rasterises every observed target s of `in` on a thread-local canvas and
// hands it to use(s, canvas); an unobserved one gets unobserved(s). Each
// target's pixels are its own raster's, so they are the same bytes on any
// thread. Where the scenes' road indices are shared (training owns a cache for
// the run) the targets are spread over `threads`: training's main thread did
// this alone while libtorch waited. Without one (the torch backend inside a
// sweep, whose batches already run in parallel) each worker would rebuild a
// scene's index in its own per-thread cache, so the rasters stay on this thread.
// Each thread's canvas serves every raster it draws, in every minibatch: a new
// one per range cleared all 5 MB and, from a worker's malloc arena, faulted its
// pages in again.
template <class Use, class Unobserved>
void for_each_raster(const ModelInput& in, RasterBackend backend, RasterThreads threads, const Use& use,
                     const Unobserved& unobserved) {
  const int n = in.batch->size();
  auto build = [&](int begin, int end) {
    thread_local RasterCanvas canvas;
    thread_local SceneContext ctx;
    for (int s = begin; s < end; ++s) {
      if (!in.observed(s)) {
        unobserved(s);
        continue;
      }
      rasterize(in, s, backend, ctx, canvas);
      use(s, std::as_const(canvas));
    }
  };
  if (!in.roads)
    build(0, n);
  else if (threads == RasterThreads::openmp)
    at::parallel_for(0, n, 1, [&](int64_t begin, int64_t end) { build(static_cast<int>(begin), static_cast<int>(end)); });
  else
    tbb::parallel_for(tbb::blocked_range<int>(0, n), [&](const tbb::blocked_range<int>& range) { build(range.begin(), range.end()); });
}

}  // namespace

torch::Tensor MotionCnnNetImpl::images(const ModelInput& in, bool channels_last) const {
  auto out = torch::empty({in.batch->size(), raster::kChannels, raster::kSize, raster::kSize},
                          channels_last ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous);
  float* pixels = out.data_ptr<float>();
  auto image = [&](int s) { return pixels + static_cast<std::size_t>(s) * raster::kFloats; };
  for_each_raster(
      in, config.raster, RasterThreads::tbb,
      [&](int s, const RasterCanvas& canvas) {
        if (channels_last)
          to_channels_last(canvas, image(s));
        else
          std::memcpy(image(s), canvas.data.data(), raster::kFloats * sizeof(float));  // the canvas is planar
      },
      [&](int s) { std::fill(image(s), image(s) + raster::kFloats, 0.f); });
  return out;
}

// Each target's patches at its own raster::kFloats of one tensor, as
// images() lays out its rasters (a raster's patches are at most that): built
// in place, in parallel, with no copy after. Only what each raster drew is
// written and read (patch_conv). The loop runs on libtorch's OpenMP threads,
// which train the step before and after it: on TBB's, the OpenMP threads still
// spinning from the last convolution and TBB's yielding workers shared the two
// cores with the rasters (an epoch 7% slower).
std::pair<torch::Tensor, torch::Tensor> MotionCnnNetImpl::patches(const ModelInput& in) const {
  const int n = in.batch->size();
  constexpr int C = raster::kChannels;
  auto blocks = torch::empty({n, C, 3}, torch::kInt64);
  auto out = torch::empty({static_cast<int64_t>(n) * static_cast<int64_t>(raster::kFloats)});
  auto* b = reinterpret_cast<kernels::PatchBlock*>(blocks.data_ptr<int64_t>());
  float* patches = out.data_ptr<float>();
  auto base = [](int s) { return static_cast<std::size_t>(s) * raster::kFloats; };
  auto blocks_of = [&](int s) { return b + static_cast<std::size_t>(s) * C; };
  for_each_raster(
      in, config.raster, RasterThreads::openmp,
      [&](int s, const RasterCanvas& canvas) {
        to_patches(canvas, config.stem_kernel, patches + base(s), blocks_of(s));
        for (int c = 0; c < C; ++c) blocks_of(s)[c].offset += base(s);
      },
      [&](int s) { std::fill(blocks_of(s), blocks_of(s) + C, kernels::PatchBlock{0, 0, 0, 0, base(s)}); });
  return {out, blocks};
}

namespace {

// The stem on a minibatch's patches (kernels::patch_conv): only the rasters'
// touched rectangles are read, forward and in the weight's gradient; the
// raster needs no gradient. Each raster's output and each channel's weight
// gradient is one kernel call, so the bytes do not depend on the threads.
struct PatchStemFn : torch::autograd::Function<PatchStemFn> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& weight, const torch::Tensor& patches,
                               const torch::Tensor& blocks) {
    const int64_t B = blocks.size(0), O = weight.size(0), C = weight.size(1), k = weight.size(2), G = raster::kSize / k;
    if (blocks.size(1) != C) throw Error("internal: the stem's patches have " + std::to_string(blocks.size(1)) + " channels, its weight " + std::to_string(C));
    const torch::Tensor w = weight.detach().permute({1, 2, 3, 0}).contiguous();  // [C][k][k][O]
    auto out = torch::empty({B, G, G, O});
    const float *p = patches.data_ptr<float>(), *wp = w.data_ptr<float>();
    const auto* bl = reinterpret_cast<const kernels::PatchBlock*>(blocks.data_ptr<int64_t>());
    float* o = out.data_ptr<float>();
    const auto& kern = kernels::kernels();
    at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
      for (int64_t r = b0; r < b1; ++r)
        kern.patch_conv(p, bl + r * C, static_cast<int>(C), static_cast<int>(k * k), wp, static_cast<int>(O), static_cast<int>(G),
                        o + r * G * G * O);
    });
    ctx->save_for_backward({patches, blocks});
    ctx->saved_data["shape"] = weight.sizes().vec();
    return out.permute({0, 3, 1, 2});  // [B, O, G, G], channels-last memory
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grad) {
    const auto s = ctx->get_saved_variables();
    const torch::Tensor &patches = s[0], &blocks = s[1];
    const auto shape = ctx->saved_data["shape"].toIntVector();
    const int64_t O = shape[0], C = shape[1], k = shape[2], B = blocks.size(0), G = raster::kSize / k;
    const torch::Tensor dout = grad[0].permute({0, 2, 3, 1}).contiguous();  // [B][G][G][O]
    auto dw = torch::empty({C, k, k, O});
    const float *p = patches.data_ptr<float>(), *d = dout.data_ptr<float>();
    const auto* bl = reinterpret_cast<const kernels::PatchBlock*>(blocks.data_ptr<int64_t>());
    float* dwp = dw.data_ptr<float>();
    const auto& kern = kernels::kernels();
    at::parallel_for(0, C, 1, [&](int64_t c0, int64_t c1) {
      kern.patch_conv_weight_grad(p, bl, static_cast<int>(B), static_cast<int>(C), static_cast<int>(c0), static_cast<int>(c1),
                                  static_cast<int>(k * k), d, static_cast<int>(O), static_cast<int>(G), dwp);
    });
    return {dw.permute({3, 0, 1, 2}).contiguous(torch::MemoryFormat::ChannelsLast), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

std::pair<torch::Tensor, torch::Tensor> MotionCnnNetImpl::forward(const torch::Tensor& images) {
  return trunk(stem_conv(images));
}

std::pair<torch::Tensor, torch::Tensor> MotionCnnNetImpl::forward_patches(const torch::Tensor& patches, const torch::Tensor& blocks) {
  return trunk(PatchStemFn::apply(stem_conv->weight, patches, blocks));
}

std::pair<torch::Tensor, torch::Tensor> MotionCnnNetImpl::trunk(const torch::Tensor& stem) {
  const int64_t B = stem.size(0);
  auto x = torch::relu(stem_bn(stem));
  for (auto& b : blocks) x = b->forward(x);
  x = x.mean({2, 3});
  const auto out = head->forward(x);
  const int64_t M = config.modes;
  auto pos = out.narrow(1, 0, M * kFutureSteps * 2).reshape({B, M, kFutureSteps, 2}) * config.output_scale;
  auto logits = out.narrow(1, M * kFutureSteps * 2, M);
  return {pos, logits};
}

MlpImpl::MlpImpl(int in, int hidden, int out) {
  l1 = register_module("l1", torch::nn::Linear(in, hidden));
  l2 = register_module("l2", torch::nn::Linear(hidden, out));
}

namespace {

// y = x W^T + b over x's last dimension, forward and backward on oneDNN's sgemm
// (sgemm.h): MultiPath++'s layers are libtorch's Linear modules (their
// parameters, names and initialisation) with their products done here,
// OpenBLAS's were a quarter of its training epoch.
struct LinearFn : torch::autograd::Function<LinearFn> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x, const torch::Tensor& w,
                               const torch::Tensor& b) {
    const int64_t in = w.size(1), out = w.size(0);
    const torch::Tensor x2 = x.reshape({-1, in}).contiguous(), wc = w.contiguous();
    // A copy, never contiguous() of the expanded bias: with one row that is a
    // view of the bias itself, and the product would accumulate into it.
    torch::Tensor y = torch::empty({x2.size(0), out});
    y.copy_(b.expand({x2.size(0), out}));
    sgemm(x2, false, wc, true, y, true);
    ctx->save_for_backward({x2, wc});
    auto shape = x.sizes().vec();
    shape.back() = out;
    return y.view(shape);
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx, torch::autograd::variable_list grad) {
    const auto s = ctx->get_saved_variables();
    const torch::Tensor &x2 = s[0], &w = s[1];
    const torch::Tensor dy = grad[0].reshape({-1, w.size(0)}).contiguous();
    const torch::Tensor dx = torch::empty_like(x2), dw = torch::empty_like(w);
    sgemm(dy, false, w, false, dx, false);
    sgemm(dy, true, x2, false, dw, false);
    auto shape = grad[0].sizes().vec();
    shape.back() = w.size(1);
    return {dx.view(shape), dw, dy.sum(0)};
  }
};

torch::Tensor linear(const torch::nn::Linear& l, const torch::Tensor& x, bool libtorch) {
  return libtorch ? torch::linear(x, l->weight, l->bias) : LinearFn::apply(x, l->weight, l->bias);
}

}  // namespace

torch::Tensor MlpImpl::forward(const torch::Tensor& x) {
  return linear(l2, torch::relu(linear(l1, x, libtorch_layers)), libtorch_layers);
}

McgImpl::McgImpl(int dim, int blocks) {
  for (int k = 0; k < blocks; ++k) {
    set_mlp.push_back(register_module("s" + std::to_string(k), Mlp(dim, dim, dim)));
    ctx_mlp.push_back(register_module("c" + std::to_string(k), Mlp(dim, dim, dim)));
  }
}

std::pair<torch::Tensor, torch::Tensor> McgImpl::forward(torch::Tensor set, const torch::Tensor& mask, torch::Tensor context) {
  const auto m = mask.unsqueeze(-1);  // [B, N, 1]
  const auto any = (mask.sum(1, true) > 0).to(set.dtype());  // [B, 1]
  for (std::size_t k = 0; k < set_mlp.size(); ++k) {
    // Context gating: each element is gated by the context; the new context is the max over the set.
    const auto gated = set_mlp[k]->forward(set) * ctx_mlp[k]->forward(context).unsqueeze(1);
    const auto pooled = std::get<0>(gated.masked_fill(m == 0, -1e30).max(1)) * any;
    set = (set + gated) * m;
    context = context + pooled;
  }
  return {set, context};
}

MultipathNetImpl::MultipathNetImpl(const MultipathConfig& c) : config(c) {
  namespace nn = torch::nn;
  const int D = c.hidden;
  state_lstm = register_module("state_lstm", nn::LSTM(nn::LSTMOptions(13, D).batch_first(true)));
  diff_lstm = register_module("diff_lstm", nn::LSTM(nn::LSTMOptions(5, D).batch_first(true)));
  step_proj = register_module("step_proj", nn::Linear(18, D));
  step_mcg = register_module("step_mcg", Mcg(D, c.mcg_blocks));
  target_mlp = register_module("target_mlp", Mlp(3 * D, D, D));
  agent_proj = register_module("agent_proj", nn::Linear(16, D));
  agent_mcg = register_module("agent_mcg", Mcg(D, c.mcg_blocks));
  road_proj = register_module("road_proj", nn::Linear(31, D));
  road_mcg = register_module("road_mcg", Mcg(D, c.mcg_blocks));
  context_mlp = register_module("context_mlp", Mlp(3 * D, D, D));
  for (int d = 0; d < c.decoders; ++d) {
    anchors.push_back(register_parameter("anchors" + std::to_string(d), torch::randn({c.modes, D}) * 0.5));
    decoder_mcg.push_back(register_module("decoder_mcg" + std::to_string(d), Mcg(D, c.mcg_blocks)));
  }
  if (c.decoders > 1) {
    queries = register_parameter("queries", torch::randn({c.modes, D}) * 0.5);
    attention = register_module("attention", nn::MultiheadAttention(nn::MultiheadAttentionOptions(D, c.attention_heads)));
  }
  head = register_module("head", Mlp(D, D, kFutureSteps * 5 + 1));
}

std::tuple<torch::Tensor, torch::Tensor, torch::Tensor, torch::Tensor> MultipathNetImpl::forward(
    const torch::Tensor& target, const torch::Tensor& agents, const torch::Tensor& agent_mask, const torch::Tensor& segments,
    const torch::Tensor& segment_mask) {
  const int64_t B = target.size(0), M = config.modes;
  const auto last_h = [&](torch::nn::LSTM& lstm, const torch::Tensor& x) {
    return libtorch_layers_ ? std::get<0>(std::get<1>(lstm->forward(x)))[0] : lstm_last_h(lstm, x);
  };
  const auto h_state = last_h(state_lstm, target.narrow(2, 0, 13)), h_diff = last_h(diff_lstm, target.narrow(2, 13, 5));  // [B, D]
  const auto step_mask = target.select(2, 7);                                     // valid
  auto [steps, step_ctx] = step_mcg->forward(linear(step_proj, target, libtorch_layers_), step_mask, h_state);
  (void)steps;
  const auto e = target_mlp->forward(torch::cat({h_state, h_diff, step_ctx}, 1));
  auto [ag, a] = agent_mcg->forward(linear(agent_proj, agents, libtorch_layers_), agent_mask, e);
  auto [rd, r] = road_mcg->forward(linear(road_proj, segments, libtorch_layers_), segment_mask, e);
  (void)ag;
  (void)rd;
  const auto ctx = context_mlp->forward(torch::cat({e, a, r}, 1));
  std::vector<torch::Tensor> modes;
  const auto ones = torch::ones({B, M}, target.options());
  for (int d = 0; d < config.decoders; ++d) {
    auto [z, zc] = decoder_mcg[static_cast<std::size_t>(d)]->forward(anchors[static_cast<std::size_t>(d)].unsqueeze(0).expand({B, M, config.hidden}), ones, ctx);
    (void)zc;
    modes.push_back(z);
  }
  torch::Tensor z = modes.front();
  if (config.decoders > 1) {
    const auto kv = torch::cat(modes, 1).transpose(0, 1);            // [E*M, B, D]
    const auto q = queries.unsqueeze(1).expand({M, B, config.hidden});  // [M, B, D]
    z = std::get<0>(attention->forward(q, kv, kv)).transpose(0, 1);   // [B, M, D]
  }
  const auto out = head->forward(z);  // [B, M, 401]
  const auto traj = out.narrow(2, 0, kFutureSteps * 5).reshape({B, M, kFutureSteps, 5});
  const auto mean = traj.narrow(3, 0, 2) * config.output_scale;
  const auto log_sigma = traj.narrow(3, 2, 2).clamp(config.log_sigma_min, config.log_sigma_max);
  const auto rho = torch::tanh(traj.select(3, 4)) * 0.95;
  const auto logits = out.select(2, kFutureSteps * 5);
  return {mean, log_sigma, rho, logits};
}

void MultipathNetImpl::libtorch_layers(bool on) {
  libtorch_layers_ = on;
  for (const auto& m : modules(/*include_self=*/false))
    if (const auto mlp = std::dynamic_pointer_cast<MlpImpl>(m)) mlp->libtorch_layers = on;
}

MultipathTensors multipath_tensors(const ModelInput& in, const MultipathConfig& c) {
  const int n = in.batch->size();
  MultipathTensors t{torch::zeros({n, kHistorySteps, kMpTargetFeatures}), torch::zeros({n, c.max_agents, kMpAgentFeatures}),
                     torch::zeros({n, c.max_agents}), torch::zeros({n, c.max_segments, kMpSegmentFeatures}),
                     torch::zeros({n, c.max_segments})};
  SceneContext ctx;
  MultipathInputs x;
  for (int s = 0; s < n; ++s) {
    multipath_features(in, s, c, ctx, x);
    std::memcpy(t.target[s].data_ptr<float>(), x.target.data(), x.target.size() * sizeof(float));
    std::memcpy(t.agents[s].data_ptr<float>(), x.agents.data(), x.agents.size() * sizeof(float));
    std::memcpy(t.segments[s].data_ptr<float>(), x.segments.data(), x.segments.size() * sizeof(float));
    if (in.observed(s)) {
      t.agent_mask[s].narrow(0, 0, x.n_agents).fill_(1.f);
      t.segment_mask[s].narrow(0, 0, x.n_segments).fill_(1.f);
    }
  }
  return t;
}

std::pair<torch::Tensor, torch::Tensor> LstmNetImpl::inputs(const ModelInput& in) const {
  const int n = in.batch->size();
  auto features = torch::zeros({n, kHistorySteps, config.num_features()}), start = torch::zeros({n, 2});
  for (int s = 0; s < n; ++s) {
    lstm_features(in, s, config, features[s].data_ptr<float>());
    float x = 0, y = 0;
    last_position(in, s, x, y);
    start[s][0] = x * config.position_scale;
    start[s][1] = y * config.position_scale;
  }
  return {features, start};
}

double sliced_backward(const std::vector<torch::Tensor>& params, int64_t n, int parts,
                       const std::function<torch::Tensor(int64_t b0, int64_t len)>& slice_loss) {
  if (parts <= 1) {
    const auto loss = slice_loss(0, n);
    loss.backward();
    return loss.item<double>();
  }
  std::vector<std::vector<torch::Tensor>> grads(static_cast<std::size_t>(parts));
  std::vector<double> losses(static_cast<std::size_t>(parts), 0.0);
  tbb::parallel_for(0, parts, [&](int p) {
    const int64_t b0 = n * p / parts, len = n * (p + 1) / parts - b0;
    if (len == 0) return;
    const auto loss = slice_loss(b0, len);
    grads[static_cast<std::size_t>(p)] = torch::autograd::grad({loss}, params, {}, false, false, /*allow_unused=*/true);
    losses[static_cast<std::size_t>(p)] = loss.item<double>();
  });
  torch::NoGradGuard guard;
  for (std::size_t i = 0; i < params.size(); ++i) {
    torch::Tensor sum;
    for (const auto& g : grads)
      if (!g.empty() && g[i].defined()) sum = sum.defined() ? sum + g[i] : g[i];
    // A gradient from one slice alone (a minibatch smaller than the slices, or a parameter
    // one slice never used) can be a view, which the optimiser's zero_grad cannot detach.
    if (sum.defined()) params[i].mutable_grad() = sum.is_view() ? sum.clone() : sum;
  }
  double loss = 0;
  for (double l : losses) loss += l;
  return loss;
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
