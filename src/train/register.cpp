// Registers the libtorch library's training and reference backend with the core.
#include <torch/torch.h>

#include "src/models/model_loading.h"
#include "src/train/openblas.h"
#include "trajrobust/torch_hooks.h"
#include "trajrobust/torch_library.h"

namespace trajrobust {

TrainResult torch_train_model(const TrainConfig& config);  // trainer.cpp

void register_torch_library() {
  register_torch_hooks({torch_train_model, make_torch_predictor, [](int threads) { torch::set_num_threads(threads); },
                        openblas::describe});
}

}  // namespace trajrobust
