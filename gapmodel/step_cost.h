#pragma once
// What one training step on one frame costs, layer by layer, for a fine-tuning
// method: trainable parameters, what must be kept from the forward pass for the
// backward pass, and multiply-accumulates per pass. Computed from the layer shapes
// of an nn::ModelSpec only; docs/gapmodel.md explains every rule.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/nn/model_spec.h"
#include "core/nn/finetune_mode.h"

namespace nanotune::gapmodel {

// Two ways to count the conv input gradient. kPaper: over the full input grid,
// Hin*Win*Cin*Cout*k*k (reproduces the paper's Table II). kTight: over the output
// grid, Hout*Wout*Cout*Cin*k*k (equal to the forward MACs), as an efficient
// transposed-convolution kernel does it.
enum class Counting { kPaper, kTight };

// MACs of one training step on one frame, by term.
struct MacCounts {
  int64_t forward = 0;           // conv and linear forward
  int64_t bn_forward = 0;        // 1 per BatchNorm element
  int64_t input_grad = 0;        // conv and linear input gradient, paper counting
  int64_t input_grad_tight = 0;  // the same, tight counting
  int64_t bn_input_grad = 0;     // 1 per element of a BatchNorm the backward pass crosses
  int64_t weight_grad = 0;       // conv and linear weight gradient (bias gradients are sums)
  int64_t bn_weight_grad = 0;    // 1 per element of a BatchNorm whose gamma trains

  // The three pass kinds the efficiency model distinguishes.
  int64_t ForwardPass() const { return forward + bn_forward; }
  int64_t InputGradPass(Counting counting) const {
    return (counting == Counting::kPaper ? input_grad : input_grad_tight) + bn_input_grad;
  }
  int64_t WeightGradPass() const { return weight_grad + bn_weight_grad; }
  int64_t Total(Counting counting) const {
    return ForwardPass() + InputGradPass(counting) + WeightGradPass();
  }
  MacCounts& operator+=(const MacCounts& other);
};

// Number formats for stored values.
enum class Precision { kFp32, kFp16, kInt8 };
int BytesPerValue(Precision precision);
std::string_view ToString(Precision precision);
// "fp32", "fp16", "int8"; throws std::invalid_argument naming the bad value.
Precision ParsePrecision(std::string_view name);

// What the forward pass leaves behind for the backward pass, per frame.
struct StoredActivations {
  int64_t elements = 0;   // values (layer inputs, BatchNorm x-hat), stored at a Precision
  int64_t mask_bits = 0;  // ReLU masks and max-pool argmax indices that cannot be recomputed

  int64_t MaskBytes() const { return (mask_bits + 7) / 8; }
  int64_t Bytes(Precision precision) const { return elements * BytesPerValue(precision) + MaskBytes(); }
  StoredActivations& operator+=(const StoredActivations& other);
};

struct LayerCost {
  int index = 0;
  std::string name;
  nn::LayerKind kind = nn::LayerKind::kReLU;
  int64_t params = 0;
  int64_t trainable_params = 0;
  bool backward_crosses = false;  // the input gradient of this layer is computed
  StoredActivations stored;
  std::string stored_what;  // "input", "x-hat", "relu mask", "argmax indices" or empty
  MacCounts macs;
};

struct StepCost {
  nn::FineTuneMode mode = nn::FineTuneMode::kAll;
  std::vector<LayerCost> layers;  // one per spec layer
  int64_t params = 0;
  int64_t trainable_params = 0;
  StoredActivations stored;  // per frame
  MacCounts macs;            // per frame
};

StepCost ComputeStepCost(const nn::ModelSpec& spec, nn::FineTuneMode mode);

}  // namespace nanotune::gapmodel
