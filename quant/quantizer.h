#pragma once
// Float model -> integer model (the float side of quant/): batch norm folded into
// each conv, per-output-channel int8 weight scales, power-of-two activation exponents
// calibrated on frames; and integer -> float for evaluation and ONNX export (plain
// float: BatchNormalization nodes carry the folded scale and offset, which OpenCV's
// dnn and the project's own ONNX reader load like any other model). docs/quant.md.

#include <span>
#include <vector>

#include <opencv2/core.hpp>

#include "core/nn/model.h"
#include "quant/int/int_model.h"
#include "quant/int/int_trainer.h"

namespace nanotune::quant {

struct QuantizeOptions {
  // Each activation exponent is the smallest that maps clip_fraction x the calibration
  // maximum into uint8; larger (rare) values saturate at 255. 1 never saturates on
  // the calibration set but wastes up to a bit. Saturation helps inference a little
  // and hurts training: the saturated activations pass no gradient. Measured on the
  // shipped sim model and the real Frontnet (mean |int8 - fp32| on a field and a sim
  // flight; the worst cosine of an integer gradient against the float one,
  // test/quant/gradient_test.cc, bn and all): 0.6 gives 0.011-0.015 and 0.950; 0.8
  // gives 0.007-0.020 and 0.9947; 1 gives 0.008-0.020 and 0.9944 (the cosines since the
  // backward's ReLU mask is the value before rounding; before, 0.91, 0.974, 0.970).
  double clip_fraction = 0.8;
};

// Throws std::invalid_argument when the model has a layer the integer path cannot
// run (see StagesFromSpec) or there are no calibration frames.
IntModel Quantize(const nn::Model& model, std::span<const cv::Mat> calibration_frames,
                  const QuantizeOptions& options = {});

// The float model the integer one computes (up to its roundings): same ModelSpec as
// `spec`, batch norm with mean 0 and variance 1 - eps carrying the folded affine map.
nn::Model Dequantize(const IntModel& model, const nn::ModelSpec& spec);

// Frames (CV_8UC1) -> the integer path's input bytes, n x h x w.
std::vector<uint8_t> FramesToBytes(std::span<const cv::Mat> frames);

// Adam learning rates in master units for each trained tensor, so that the integer
// Adam steps parameters by `lr` in the float model's units (weights as unfolded
// conv weights, multipliers as batch-norm gamma, offsets as beta / bias). `float_model`
// is the model `model` was quantized from (for the batch-norm variances). The host part
// only: it hands the IEEE bits of `lr` and of the variances to the integer
// AdamLearningRatesQ (quant/int/learning_rates.h), which does the arithmetic.
std::vector<LearningRates> AdamLearningRates(const IntTrainer& trainer, const IntModel& model,
                                             const nn::Model& float_model, double lr);

}  // namespace nanotune::quant
