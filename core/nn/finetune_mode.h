#pragma once
// The paper's fine-tuning methods and which parameters each one trains. Part of the
// model description: the float and integer trainers and the cost model share it.

#include <string>
#include <string_view>
#include <vector>

#include "core/nn/model_spec.h"

namespace nanotune::nn {

enum class FineTuneMode {
  kAll,                // "all": every weight and bias
  kBatchNormOnly,      // "bn": BatchNorm gamma and beta
  kLastLayerOnly,      // "fc": the last Linear layer's weight and bias
  kBiasOnly,           // "bias": every bias (BN beta, conv and linear biases)
  kBiasAndLastLayer,   // "bias_fc": every bias and the last Linear layer's weight
};

// A parameter's role: BatchNorm gamma is a weight, beta a bias.
enum class ParamRole { kWeight, kBias };

std::string_view ToString(FineTuneMode mode);
// Parses "all", "bn", "fc", "bias", "bias_fc"; throws std::invalid_argument naming
// the bad value and listing the valid ones.
FineTuneMode ParseFineTuneMode(std::string_view name);
const std::vector<FineTuneMode>& AllFineTuneModes();

// Whether `mode` trains the `role` parameter of layer `layer_index` of `spec`
// (false for layers that have no such parameter).
bool Trains(FineTuneMode mode, const ModelSpec& spec, int layer_index, ParamRole role);

// Number of parameters the mode trains.
int64_t TrainableParameterCount(FineTuneMode mode, const ModelSpec& spec);

// Index of the first layer that holds a trained parameter: the backward pass
// stops there (no input gradient is needed in front of it). -1 if none.
int FirstTrainedLayer(FineTuneMode mode, const ModelSpec& spec);

}  // namespace nanotune::nn
