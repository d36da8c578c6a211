#pragma once
// Float layers of the network (the GAP9 path). Each layer runs forward and backward
// on channel-major batch activations (core/nn/internal/activation.h). What the backward pass
// must compute is declared up front (BackwardNeeds), so a layer keeps only what that
// backward needs and does no work a fine-tuning method does not ask for.

#include <cstdint>
#include <memory>

#include "core/nn/internal/activation.h"
#include "core/nn/model.h"
#include "core/nn/training_config.h"

namespace nanotune::nn {

struct LayerContext {
  int threads = 1;
  bool training = false;  // keep what the declared backward needs
  BatchNormMode batch_norm = BatchNormMode::kRunningStatistics;
  bool dropout = false;   // apply dropout (training only)
  uint64_t dropout_seed = 0;
  uint64_t step = 0;      // training step, mixes into the dropout mask
};

struct BackwardNeeds {
  bool input_grad = false;   // dL/dx, for the layer in front
  bool weight_grad = false;  // dL/dweight (BN: gamma)
  bool bias_grad = false;    // dL/dbias (BN: beta)
  bool any() const { return input_grad || weight_grad || bias_grad; }
};

class Layer {
 public:
  // `params` may be null for layers without parameters; it must outlive the layer.
  Layer(const LayerSpec& spec, LayerParameters* params) : spec_(spec), params_(params) {}
  virtual ~Layer() = default;
  Layer(const Layer&) = delete;
  Layer& operator=(const Layer&) = delete;

  const LayerSpec& spec() const { return spec_; }
  void set_backward_needs(BackwardNeeds needs) { needs_ = needs; }
  const BackwardNeeds& backward_needs() const { return needs_; }
  // Whether Backward reads the forward input x (the caller must then keep x alive).
  virtual bool backward_reads_input() const { return false; }

  virtual void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) = 0;
  // x is the forward input (valid only when backward_reads_input()); dx is null when
  // no input gradient is needed. Gradients are written (not accumulated).
  virtual void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                        const LayerContext& ctx) = 0;
  // Bytes this layer kept for backward from the last training forward (not counting x).
  virtual int64_t kept_bytes() const { return 0; }

  Tensor& weight_grad() { return weight_grad_; }
  Tensor& bias_grad() { return bias_grad_; }
  LayerParameters* params() { return params_; }

 protected:
  LayerSpec spec_;
  LayerParameters* params_;
  BackwardNeeds needs_;
  Tensor weight_grad_;
  Tensor bias_grad_;
};

// Creates the float layer for `spec`.
std::unique_ptr<Layer> MakeLayer(const LayerSpec& spec, LayerParameters* params);

}  // namespace nanotune::nn
