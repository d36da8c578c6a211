#pragma once
// Fine-tuning and evaluation on the integer (GAP8) path with the float path's
// options, items, batch order and augmentation draws (core/train/finetune.h). The host
// side here selects the items (train::BuildFineTuneItems), reads the frames, hands
// poses and options over as IEEE bits and reports; the batches and their augmentation,
// the Q16 targets, the learning rates and every forward, backward, loss and update run
// in nanotune_quant_int (docs/quant.md, "Integer end to end").

#include <span>
#include <string>
#include <vector>

#include "core/data/flight.h"
#include "core/nn/model.h"
#include "core/train/finetune.h"
#include "quant/int/batch.h"
#include "quant/int/int_model.h"
#include "quant/quantizer.h"

namespace nanotune::quant {

// Quantizes `model` calibrated on up to `max_frames` flight frames spread evenly
// over `frames` (the deployment's own frames: the drone has them).
IntModel QuantizeOnFlight(const nn::Model& model, const data::Flight& flight, std::span<const int> frames,
                          int max_frames = 128);

// The items in Q16 (the poses' IEEE bits through FixedFromDoubleBits: the same values
// as std::llround(v * 2^16)); throws std::invalid_argument naming a pose that does not
// fit int32.
FineTuneItemsQ ToItemsQ(const train::FineTuneItems& items);
// The options in integer form (Q16 ranges, 53-bit Bernoulli thresholds), from bits.
AugmentationOptionsQ ToAugmentationOptionsQ(const data::AugmentationOptions& options);
// Pointers to the flight frames the items use (each checked: CV_8UC1 of the frame
// size); copies of frames that are not contiguous go to `copies`, which must outlive
// the set.
FrameSet FlightFrameSet(const data::Flight& flight, const FineTuneItemsQ& items, std::vector<cv::Mat>* copies);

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
