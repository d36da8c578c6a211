#pragma once
// Fine-tuning and evaluation on the integer (GAP8) path with the float path's
// options, items, batches, order and augmentation (core/train/finetune.h): only the
// arithmetic differs. The float side here converts labels and odometry to Q16 and
// reports; every forward, backward, loss and update runs in nanotune_quant_int.

#include <span>
#include <string>
#include <vector>

#include "core/data/flight.h"
#include "core/nn/model.h"
#include "core/train/finetune.h"
#include "quant/int/int_model.h"
#include "quant/quantizer.h"

namespace nanotune::quant {

// Quantizes `model` calibrated on up to `max_frames` flight frames spread evenly
// over `frames` (the deployment's own frames: the drone has them).
IntModel QuantizeOnFlight(const nn::Model& model, const data::Flight& flight, std::span<const int> frames,
                          int max_frames = 128);

// Fine-tunes `model` in place from the float model it was quantized from (its
// description and the learning-rate units). Throws std::invalid_argument for options
// the integer path does not have (batch-statistics batch norm).
train::FineTuneReport FineTuneInt(IntModel& model, const nn::Model& float_model, const data::Flight& flight,
                                  std::span<const int> finetune_frames, const train::FineTuneOptions& options);

std::vector<geometry::Pose4d> PredictFramesInt(const IntModel& model, const data::Flight& flight,
                                               std::span<const int> frames, int threads = 2);
train::Evaluation EvaluateIntModel(const IntModel& model, const data::Flight& flight, std::span<const int> frames,
                                   int threads = 2);

// Loads an integer model file (.ntq) or quantizes an ONNX model calibrated on
// `flight` (all its frames as candidates); `float_model` receives the float model
// (the dequantized one for a .ntq file).
IntModel LoadOrQuantize(const std::string& path, const data::Flight& flight, nn::Model* float_model);

}  // namespace nanotune::quant
