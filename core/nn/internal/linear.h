#pragma once
// Fully connected layer on feature-major activations: Y (out x N) = W X + b.

#include "core/nn/internal/layer.h"

namespace nanotune::nn {

class Linear : public Layer {
 public:
  Linear(const LayerSpec& spec, LayerParameters* params);

  bool backward_reads_input() const override { return needs_.weight_grad; }
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
};

}  // namespace nanotune::nn
