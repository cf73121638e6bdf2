// The learned models' tests share one fixture: a small generated train/val
// split, the LSTM's training config on it, and seeded random weights as the
// sweep would find them. tests/test_inference.cpp holds the engine against
// libtorch and the weights' errors; tests/test_training.cpp the hand-written
// training pieces against libtorch's gradients and how `train` behaves.
// One class in a named namespace, so both files' tests are one suite.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "datasets/synthetic/generator.h"
#include "src/models/model_loading.h"
#include "src/train/torch_models.h"
#include "tests/test_util.h"
#include "trajrobust/dataset_writer.h"
#include "trajrobust/train.h"

namespace trajrobust::learned_tests {

class Learned : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    DatasetWriteOptions opt;
    opt.scenes_per_shard = 10;
    write_dataset(dir_->file("train"), 20, [](uint64_t i) { return synth::generate_scene(5, i); }, opt);
    write_dataset(dir_->file("val"), 6, [](uint64_t i) { return synth::generate_scene(6, i); }, opt);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  // Training the LSTM on the suite's data into dir_/name.
  static TrainConfig lstm_training(const std::string& name) {
    TrainConfig cfg;
    cfg.model = "lstm";
    cfg.train = list_shards({dir_->file("train")});
    cfg.val = list_shards({dir_->file("val")});
    cfg.out = dir_->file(name);
    return cfg;
  }
  // Freshly initialised (seeded) weights written as the sweep would find them.
  static std::string random_weights(const std::string& model) {
    torch::manual_seed(3);
    const auto arch = architecture(model);
    TensorFile f;
    if (model == "lstm") {
      torchm::LstmNet net(LstmConfig::from_json(arch));
      f = torchm::to_tensors(*net);
    } else if (model.rfind("multipath", 0) == 0) {
      torchm::MultipathNet net(MultipathConfig::from_json(arch));
      f = torchm::to_tensors(*net);
    } else {
      torchm::MotionCnnNet net(MotionCnnConfig::from_json(arch));
      // Non-trivial batch-norm statistics, so the engine's folding is exercised.
      torch::NoGradGuard guard;
      for (auto& b : net->named_buffers()) {
        if (b.key().find("running_mean") != std::string::npos) b.value().uniform_(-0.5, 0.5);
        if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 2.0);
      }
      for (auto& p : net->named_parameters())
        if (p.key().find("b") != std::string::npos && p.key().find(".weight") != std::string::npos && p.value().dim() == 1)
          p.value().uniform_(0.5, 1.5);
      f = torchm::to_tensors(*net);
    }
    f.metadata[kMetaModel] = model;
    f.metadata[kMetaArchitecture] = arch.dump();
    const std::string wdir = dir_->file("weights");
    std::filesystem::create_directories(wdir);
    write_safetensors(wdir + "/" + model + ".safetensors", f);
    return wdir;
  }
  static inline testing::TempDir* dir_ = nullptr;
};

}  // namespace trajrobust::learned_tests
