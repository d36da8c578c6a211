#pragma once
// The parameter-free layers: ReLU, MaxPool2d, Dropout, Flatten.

#include "core/nn/internal/layer.h"
#include "core/nn/internal/packed_bits.h"

namespace nanotune::nn {

class ReLU : public Layer {
 public:
  explicit ReLU(const LayerSpec& spec) : Layer(spec, nullptr) {}
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override { return mask_.bytes(); }

 private:
  PackedBits mask_;  // one bit per element: x > 0, kept only when backward needs it
};

// Max pooling without padding; keeps the argmax of each window as a packed index.
class MaxPool2d : public Layer {
 public:
  explicit MaxPool2d(const LayerSpec& spec) : Layer(spec, nullptr) {}
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override { return argmax_.bytes(); }

 private:
  PackedBits argmax_;  // per output: kh * kernel + kw of the maximum
};

// Inverted dropout (PyTorch): kept values are scaled by 1 / (1 - p). The mask is a
// hash of (seed, step, sample, feature), so it does not depend on thread count or
// batch composition.
class Dropout : public Layer {
 public:
  explicit Dropout(const LayerSpec& spec) : Layer(spec, nullptr) {}
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override { return active_ && needs_.input_grad ? mask_.bytes() : 0; }

 private:
  bool active_ = false;  // whether the last forward dropped anything
  PackedBits mask_;      // one bit per element: kept
};

// C x H x W -> (C*H*W) x 1 x 1, in PyTorch's order (c, h, w).
class Flatten : public Layer {
 public:
  explicit Flatten(const LayerSpec& spec) : Layer(spec, nullptr) {}
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
};

}  // namespace nanotune::nn
