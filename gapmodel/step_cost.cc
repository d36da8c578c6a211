#include "gapmodel/step_cost.h"

#include <stdexcept>

namespace nanotune::gapmodel {

using nn::LayerKind;
using nn::FineTuneMode;
using nn::ParamRole;

MacCounts& MacCounts::operator+=(const MacCounts& o) {
  forward += o.forward;
  bn_forward += o.bn_forward;
  input_grad += o.input_grad;
  input_grad_tight += o.input_grad_tight;
  bn_input_grad += o.bn_input_grad;
  weight_grad += o.weight_grad;
  bn_weight_grad += o.bn_weight_grad;
  return *this;
}

StoredActivations& StoredActivations::operator+=(const StoredActivations& o) {
  elements += o.elements;
  mask_bits += o.mask_bits;
  return *this;
}

int BytesPerValue(Precision precision) {
  switch (precision) {
    case Precision::kFp32: return 4;
    case Precision::kFp16: return 2;
    case Precision::kInt8: return 1;
  }
  return 4;
}

std::string_view ToString(Precision precision) {
  switch (precision) {
    case Precision::kFp32: return "fp32";
    case Precision::kFp16: return "fp16";
    case Precision::kInt8: return "int8";
  }
  return "?";
}

Precision ParsePrecision(std::string_view name) {
  for (Precision p : {Precision::kFp32, Precision::kFp16, Precision::kInt8}) {
    if (ToString(p) == name) return p;
  }
  throw std::invalid_argument("unknown precision '" + std::string(name) + "' (expected fp32, fp16 or int8)");
}

namespace {

int BitsToIndex(int choices) {
  int bits = 0;
  while ((1 << bits) < choices) ++bits;
  return bits;
}

bool IsShapeOrElementwise(LayerKind kind) {
  return kind == LayerKind::kReLU || kind == LayerKind::kMaxPool2d || kind == LayerKind::kDropout ||
         kind == LayerKind::kFlatten;
}

}  // namespace

StepCost ComputeStepCost(const nn::ModelSpec& spec, FineTuneMode mode) {
  const int n = static_cast<int>(spec.layers.size());
  const int first_trained = nn::FirstTrainedLayer(mode, spec);
  auto trains_weight = [&](int i) { return nn::Trains(mode, spec, i, ParamRole::kWeight); };
  auto trains_bias = [&](int i) { return nn::Trains(mode, spec, i, ParamRole::kBias); };

  // Tensor t is the input of layer t (t = n: the network output). A conv or linear
  // layer whose weight trains keeps its input; a BatchNorm whose gamma trains keeps
  // x-hat, from which its output is recomputed cheaply. A ReLU mask or a max-pool
  // argmax need not be stored when its input can be recovered that way.
  std::vector<bool> stored_input(n + 1, false);
  for (int i = 0; i < n; ++i) {
    const LayerKind kind = spec.layers[i].kind;
    if ((kind == LayerKind::kConv2d || kind == LayerKind::kLinear) && trains_weight(i)) stored_input[i] = true;
  }
  std::vector<bool> recoverable(n + 1, false);
  recoverable[0] = stored_input[0];
  for (int i = 0; i < n; ++i) {
    const LayerKind kind = spec.layers[i].kind;
    recoverable[i + 1] = stored_input[i + 1] || (kind == LayerKind::kBatchNorm2d && trains_weight(i)) ||
                         (IsShapeOrElementwise(kind) && recoverable[i]);
  }
  // A flatten is a pure reshape: a kept output gives back its input.
  for (int i = n - 1; i >= 0; --i) {
    if (spec.layers[i].kind == LayerKind::kFlatten && recoverable[i + 1]) recoverable[i] = true;
  }

  StepCost cost;
  cost.mode = mode;
  for (int i = 0; i < n; ++i) {
    const nn::LayerSpec& layer = spec.layers[i];
    LayerCost lc;
    lc.index = i;
    lc.name = layer.name;
    lc.kind = layer.kind;
    lc.params = layer.ParameterCount();
    lc.trainable_params = (trains_weight(i) ? layer.WeightCount() : 0) + (trains_bias(i) ? layer.BiasCount() : 0);
    // The backward pass runs from the loss down to the first trained layer; every
    // layer above that one must pass the gradient on to its input.
    lc.backward_crosses = first_trained >= 0 && i > first_trained;
    const int64_t in_elements = layer.input.count();
    const int64_t out_elements = layer.output.count();
    switch (layer.kind) {
      case LayerKind::kConv2d:
      case LayerKind::kLinear: {
        lc.macs.forward = layer.ForwardMacs();
        if (lc.backward_crosses) {
          const int64_t taps = int64_t{layer.kernel > 0 ? layer.kernel * layer.kernel : 1};
          lc.macs.input_grad = layer.kind == LayerKind::kConv2d
                                   ? in_elements * layer.output.c * taps  // Hin*Win*Cin * Cout*k*k
                                   : layer.ForwardMacs();
          lc.macs.input_grad_tight = layer.ForwardMacs();
        }
        if (trains_weight(i)) {
          lc.macs.weight_grad = layer.ForwardMacs();
          lc.stored.elements = in_elements;
          lc.stored_what = "input";
        }
        break;
      }
      case LayerKind::kBatchNorm2d:
        lc.macs.bn_forward = in_elements;
        if (lc.backward_crosses) lc.macs.bn_input_grad = in_elements;
        if (trains_weight(i)) {
          lc.macs.bn_weight_grad = in_elements;
          lc.stored.elements = in_elements;
          lc.stored_what = "x-hat";
        }
        break;
      case LayerKind::kReLU:
        if (lc.backward_crosses && !recoverable[i] && !recoverable[i + 1]) {
          lc.stored.mask_bits = out_elements;
          lc.stored_what = "relu mask";
        }
        break;
      case LayerKind::kMaxPool2d:
        if (lc.backward_crosses && !recoverable[i]) {
          lc.stored.mask_bits = out_elements * BitsToIndex(layer.kernel * layer.kernel);
          lc.stored_what = "argmax indices";
        }
        break;
      case LayerKind::kDropout:  // its mask is regenerated from the step's seed
      case LayerKind::kFlatten:
        break;
    }
    cost.params += lc.params;
    cost.trainable_params += lc.trainable_params;
    cost.stored += lc.stored;
    cost.macs += lc.macs;
    cost.layers.push_back(std::move(lc));
  }
  return cost;
}

}  // namespace nanotune::gapmodel
