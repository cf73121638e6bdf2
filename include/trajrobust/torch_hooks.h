// What the libtorch library (src/train/, built with -DTRAJROBUST_WITH_TORCH=ON)
// plugs into the core: training and the `--backend torch` reference. The core
// links no libtorch; it calls through these hooks, which a build without the
// library leaves empty, and then says so in one line.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "trajrobust/predictor.h"
#include "trajrobust/safetensors.h"
#include "trajrobust/train.h"

namespace trajrobust {

struct TorchHooks {
  TrainResult (*train)(const TrainConfig&) = nullptr;
  std::unique_ptr<Predictor> (*make_predictor)(std::string_view name, const TensorFile& f, const std::string& where,
                                               const ModelOptions& options) = nullptr;
  // libtorch's intra-op threads for the whole process.
  void (*set_threads)(int threads) = nullptr;
  // The BLAS under libtorch's CPU matrix products and its kernels, for
  // `info --cpu` ("" if it cannot tell).
  std::string (*blas)() = nullptr;
};

void register_torch_hooks(const TorchHooks& hooks);
bool torch_available();
// The hooks, or Error("<what> needs libtorch, and this trajrobust was built without it ...").
const TorchHooks& torch_hooks(std::string_view what);

}  // namespace trajrobust
