#include "core/nn/finetune_mode.h"

#include <stdexcept>

namespace nanotune::nn {

std::string_view ToString(FineTuneMode mode) {
  switch (mode) {
    case FineTuneMode::kAll: return "all";
    case FineTuneMode::kBatchNormOnly: return "bn";
    case FineTuneMode::kLastLayerOnly: return "fc";
    case FineTuneMode::kBiasOnly: return "bias";
    case FineTuneMode::kBiasAndLastLayer: return "bias_fc";
  }
  return "?";
}

const std::vector<FineTuneMode>& AllFineTuneModes() {
  static const std::vector<FineTuneMode> modes = {
      FineTuneMode::kAll, FineTuneMode::kBatchNormOnly, FineTuneMode::kLastLayerOnly,
      FineTuneMode::kBiasOnly, FineTuneMode::kBiasAndLastLayer};
  return modes;
}

FineTuneMode ParseFineTuneMode(std::string_view name) {
  for (FineTuneMode mode : AllFineTuneModes()) {
    if (ToString(mode) == name) return mode;
  }
  throw std::invalid_argument("unknown fine-tuning method '" + std::string(name) +
                              "' (expected one of: all, bn, fc, bias, bias_fc)");
}

bool Trains(FineTuneMode mode, const ModelSpec& spec, int layer_index, ParamRole role) {
  const nn::LayerSpec& layer = spec.layers.at(layer_index);
  const bool exists = role == ParamRole::kWeight ? layer.WeightCount() > 0 : layer.BiasCount() > 0;
  if (!exists) return false;
  const bool is_last_linear = layer_index == spec.LastLinearIndex();
  switch (mode) {
    case FineTuneMode::kAll: return true;
    case FineTuneMode::kBatchNormOnly: return layer.kind == nn::LayerKind::kBatchNorm2d;
    case FineTuneMode::kLastLayerOnly: return is_last_linear;
    case FineTuneMode::kBiasOnly: return role == ParamRole::kBias;
    case FineTuneMode::kBiasAndLastLayer: return role == ParamRole::kBias || is_last_linear;
  }
  return false;
}

int64_t TrainableParameterCount(FineTuneMode mode, const ModelSpec& spec) {
  int64_t total = 0;
  for (int i = 0; i < static_cast<int>(spec.layers.size()); ++i) {
    if (Trains(mode, spec, i, ParamRole::kWeight)) total += spec.layers[i].WeightCount();
    if (Trains(mode, spec, i, ParamRole::kBias)) total += spec.layers[i].BiasCount();
  }
  return total;
}

int FirstTrainedLayer(FineTuneMode mode, const ModelSpec& spec) {
  for (int i = 0; i < static_cast<int>(spec.layers.size()); ++i) {
    if (Trains(mode, spec, i, ParamRole::kWeight) || Trains(mode, spec, i, ParamRole::kBias)) return i;
  }
  return -1;
}

}  // namespace nanotune::nn
