// Model features built from a ModelInput: the one place each model's input
// encoding is defined, shared by training, the engine and the torch backend.
#pragma once

#include "trajrobust/model_config.h"
#include "trajrobust/model_input.h"

namespace trajrobust {

inline constexpr int kLstmFeatures = 13;

// [kHistorySteps][kLstmFeatures] for one target: x, y, heading, vx, vy, width,
// length, valid, one-hot type; zeros at invalid steps but for the type.
void lstm_features(const ModelInput& in, int slot, const LstmConfig& c, float* out);

// The target's position at its last observation, in its agent frame (the LSTM decoder's start).
void last_position(const ModelInput& in, int slot, float& x, float& y);

// Ground-truth future in the target's agent frame, for training: [kFutureSteps] each.
void future_in_frame(const ModelInput& in, int slot, float* x, float* y, float* valid);

}  // namespace trajrobust
