#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "src/cli/args.h"
#include "src/cli/commands.h"
#include "src/cli/progress.h"
#include "trajrobust/shard.h"
#include "trajrobust/train.h"

namespace trajrobust::cli {

namespace {
const CommandSpec kSpec{
    "train",
    "Train a learned model with libtorch on shards, keep the weights with the best validation\n"
    "minADE (safetensors, with the configuration and provenance in the metadata) and a\n"
    "checkpoint FILE.ckpt.* to resume from after an interruption.",
    "",
    {{"model", "M", "model to train: lstm, motioncnn, multipath or multipath_ens", ""},
     {"architecture", "NAME", "configuration in models/architectures.json", "the model's name"},
     {"data", "PATH[,PATH]", "training shards (files or folders)", ""},
     {"val", "PATH[,PATH]", "validation shards", ""},
     {"out", "FILE", "weights file to write (.safetensors)", ""},
     {"augment", "P[,P]", "retrain with perturbed copies (e.g. late_detection)", ""},
     {"augment-ratio", "R", "perturbed copies per original sample, 0..1", "1"},
     {"epochs", "E", "epochs (0: the architecture's default)", "0"},
     {"batch", "N", "minibatch size (0: the architecture's default)", "0"},
     {"lr", "X", "learning rate (0: the architecture's default)", "0"},
     {"seed", "S", "seed", "0"},
     {"device", "D", "cpu, or cuda with a CUDA build of libtorch", "cpu"},
     {"threads", "N", "cores to train on (0: all): MotionCNN's libtorch threads, the LSTM's and MultiPath++'s slices of each step", "0"},
     {"quiet", "", "no progress on stderr", ""}}};

}  // namespace

int cmd_train(int argc, char** argv) {
  const auto args = Args::parse(kSpec, argc, argv);
  if (!args) return 0;
  TrainConfig cfg;
  cfg.model = args->required("model");
  if (args->has("architecture")) cfg.architecture = args->str("architecture");
  cfg.train = list_shards(split_commas(args->required("data")));
  cfg.val = list_shards(split_commas(args->required("val")));
  cfg.out = args->required("out");
  cfg.data_label = args->str("data");
  if (args->has("augment")) cfg.augment = parse_perturbation_list(args->str("augment"), "--augment");
  cfg.augment_ratio = args->number("augment-ratio", false);
  if (cfg.augment_ratio > 1) throw UsageError("--augment-ratio: " + args->str("augment-ratio") + " is above 1");
  cfg.epochs = static_cast<int>(args->integer("epochs", 0, 100000));
  cfg.batch_size = static_cast<int>(args->integer("batch", 0, 1 << 16));
  cfg.learning_rate = args->number("lr", false);
  cfg.seed = args->seed("seed");
  cfg.device = args->str("device");
  cfg.threads = static_cast<int>(args->integer("threads", 0, 1024));
  Progress progress("train " + cfg.model, "steps", !args->has("quiet"));
  cfg.progress = [&](int epoch, int epochs, int step, int steps, double loss, double) {
    char detail[64];
    std::snprintf(detail, sizeof detail, "epoch %d/%d, loss %.4f", epoch, epochs, loss);
    // Steps over the whole run; an epoch resumed from a checkpoint counts as done.
    progress.update(static_cast<uint64_t>(epoch - 1) * steps + step, static_cast<uint64_t>(epochs) * steps, detail);
  };
  cfg.epoch_done = [&](int epoch, double loss, double val, bool best, double secs) {
    char text[128];
    std::snprintf(text, sizeof text, "epoch %d done: train loss %.4f, val minADE %.4f m%s (%.0f s)", epoch, loss, val,
                  best ? " (best, saved)" : "", secs);
    progress.line(text);
  };
  const TrainResult r = train_model(cfg);
  std::cout << "trained " << cfg.model << (r.resumed ? " (resumed)" : "") << ": best val minADE " << r.best_val_min_ade
            << " m at epoch " << r.best_epoch << " of " << r.epochs_run << ", " << r.seconds << " s; weights in " << cfg.out
            << "\n";
  return 0;
}

}  // namespace trajrobust::cli
