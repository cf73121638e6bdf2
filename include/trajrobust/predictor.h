// The predictor interface every model implements, the predictions it fills,
// and the model registry.
#pragma once

#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "trajrobust/aligned.h"
#include "trajrobust/model_input.h"
#include "trajrobust/raster.h"

namespace trajrobust {

inline constexpr int kMaxModes = 6;

// [capacity][modes][kFutureSteps] positions and [capacity][modes] probabilities.
// Models write agent-frame positions; the sweep maps them to the world frame.
struct Prediction {
  Prediction(int capacity, int modes);
  int modes;
  AlignedVector<float> x, y, prob;
  std::size_t at(int slot, int mode) const {
    return (static_cast<std::size_t>(slot) * modes + mode) * kFutureSteps;
  }
  // Agent frame -> world frame, for every filled slot.
  void to_world(const ModelInput& in);
};

// Which weight matrices an int8 version quantises, and the activation point
// whose calibrated range quantises each one's input (docs/quantization.md).
// Weights of one non-empty `group` share their per-output-channel scales, so
// the engine can concatenate them into one GEMM (an LSTM layer's [W_ih | W_hh]).
struct QuantPoint {
  std::string weight, point, group;
};
using QuantPlan = std::vector<QuantPoint>;

class Predictor {
 public:
  virtual ~Predictor() = default;
  virtual std::string_view name() const = 0;
  virtual uint32_t uses() const = 0;  // InputBits of what the model reads
  virtual int modes() const = 0;
  // Fills out.x / out.y (agent frame) and out.prob for every slot with an observation.
  virtual void predict(const ModelInput& in, Prediction& out) const = 0;
  // The same for several inputs of one batch (the sweep's perturbations):
  // outs[k] gets exactly what predict(*inputs[k], *outs[k]) writes. A model
  // may share work between them (MotionCNN keeps the raster layers they have
  // in common); by default each input is predicted in turn.
  virtual void predict_each(std::span<const ModelInput* const> inputs, std::span<Prediction* const> outs) const {
    for (std::size_t k = 0; k < inputs.size(); ++k) predict(*inputs[k], *outs[k]);
  }
  // An fp32 engine model's quantisation plan (empty for others).
  virtual QuantPlan quant_plan() const { return {}; }
  // The multiply-accumulates of one target's forecast where the model's shape
  // alone fixes them (MotionCNN's convolutions, the LSTM's gate products); 0
  // where they depend on the scene (MultiPath++'s sets) or are no matrix work
  // (CV). What `trajrobust info --compute` prints and bench-paper's floor counts.
  virtual uint64_t macs_per_target() const { return 0; }
};

enum class Backend { kEngine, kTorch };
// The engine's arithmetic: int8 loads <name>.int8.safetensors (trajrobust quantize).
enum class Precision { kInt8, kFp32 };
std::string_view precision_name(Precision p);
// "int8" or "fp32"; anything else is an Error naming `flag`.
Precision parse_precision(std::string_view text, std::string_view flag = "--precision");

struct ModelOptions {
  std::string weights_dir;  // learned models load <weights_dir>/<name>.safetensors
  Backend backend = Backend::kEngine;
  Precision precision = Precision::kFp32;
  // MotionCNN's rasteriser; unset: the one its weights were trained on.
  std::optional<RasterBackend> raster;
};

// The models this build knows, by name ("cv", "lstm", ...).
std::vector<std::string> model_names();
bool is_learned(std::string_view name);
// How tables and figures name a model ("MultiPath++"); an unknown name as it is.
std::string_view model_display_name(std::string_view name);
// Throws Error naming --models or the weights file on any problem.
std::unique_ptr<Predictor> make_predictor(std::string_view name, const ModelOptions& options = {});
// The default weights folder: the shipped models/ (data_dir.h says where it is looked for).
std::string default_weights_dir();
// Where a model's weights are for a precision: <dir>/<name>.safetensors or <dir>/<name>.int8.safetensors.
std::string weights_path(std::string_view name, const ModelOptions& options);

}  // namespace trajrobust
