// Training the learned models with libtorch (the study's protocol, plus
// perturbation-augmented retraining).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "trajrobust/perturbation.h"

namespace trajrobust {

struct TrainConfig {
  std::string model;                    // "lstm", ...
  std::string architecture;             // configuration name in models/architectures.json (default: model)
  std::vector<std::string> train, val;  // shard paths
  std::string out;                      // weights file (.safetensors); CheckpointFiles beside it hold the resumable state
  std::vector<Perturbation> augment;    // retraining: the training set plus perturbed copies
  double augment_ratio = 1.0;           // perturbed copies per original sample, in [0, 1]
  int epochs = 0;                       // 0: the architecture's default
  int batch_size = 0;                   // 0: the architecture's default
  double learning_rate = 0;             // 0: the architecture's default
  uint64_t seed = 0;
  std::string device = "cpu";
  int threads = 0;                      // 0: all cores
  // The training benchmark's reference (bench/bench_train.cpp), how `reproduce`
  // trained until 2026-12-18: one whole-minibatch step, libtorch threading each
  // operation (the LSTM: OpenBLAS's own threads, its decoder libtorch's LSTM
  // stepped 80 times), MotionCNN's tensors in NCHW, MultiPath++ on libtorch's
  // Linear and LSTM modules.
  bool libtorch_defaults = false;
  std::string data_label;               // what --data / --val said, for the provenance
  // Progress: (epoch, epochs, step, steps, running loss, seconds so far).
  std::function<void(int, int, int, int, double, double)> progress;
  // After each epoch: (epoch, train loss, val minADE, best so far, seconds).
  std::function<void(int, double, double, bool, double)> epoch_done;
};

struct TrainResult {
  int epochs_run = 0, best_epoch = 0;
  double best_val_min_ade = 0, seconds = 0;
  bool resumed = false;
};

// The resumable state `train` keeps beside its weights FILE, each FILE + suffix:
// what a saved state resumes (JSON, written last), the model's and the optimiser's tensors.
struct CheckpointFiles {
  static constexpr std::string_view kState = ".ckpt.json", kModel = ".ckpt.model.pt", kOptimizer = ".ckpt.optim.pt";
};
// Removes FILE's checkpoint, so that the next training of FILE starts afresh.
inline void remove_checkpoint(const std::string& weights) {
  for (const auto suffix : {CheckpointFiles::kState, CheckpointFiles::kModel, CheckpointFiles::kOptimizer})
    std::filesystem::remove(weights + std::string(suffix));
}

// Trains through the libtorch library (torch_hooks.h); a build without it throws Error.
TrainResult train_model(const TrainConfig& config);

}  // namespace trajrobust
