#pragma once
// The float network (GAP9 path): a Model plus its layers, an inference path with
// batch norm folded into the convolutions, and a training path whose forward keeps
// only what the configured fine-tuning method's backward needs.

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/nn/model.h"
#include "core/nn/tensor.h"
#include "core/nn/training_config.h"

namespace nanotune::nn {

class NetworkImpl;  // core/nn/internal/network_impl.h: layers, kernels, buffers

// A parameter that the configured method trains, with its gradient from the last Backward.
struct TrainedParameter {
  std::string name;  // e.g. "features.1.weight"
  Tensor* value;
  Tensor* grad;
};

class Network {
 public:
  explicit Network(Model model);  // throws std::invalid_argument on inconsistent shapes
  ~Network();
  Network(Network&&) noexcept;
  Network& operator=(Network&&) noexcept;

  const Model& model() const;
  const ModelSpec& spec() const;
  void set_threads(int threads);
  int threads() const;

  // Inference: images [N, c, h, w] as the spec's input (pixel values as floats) ->
  // outputs [N, out]. Running-statistics batch norm, no dropout.
  Tensor Predict(const Tensor& images);

  void ConfigureTraining(const TrainingConfig& config);
  const TrainingConfig& training_config() const;
  // Training forward at training step `step` (mixes into the dropout mask).
  Tensor TrainingForward(const Tensor& images, uint64_t step);
  // dL/doutputs [N, out] of the last TrainingForward -> gradients of the trained parameters.
  void Backward(const Tensor& output_grad);
  std::vector<TrainedParameter> TrainedParameters();

  // Bytes kept by the last TrainingForward for the backward pass, per frame.
  double KeptBytesPerFrame() const;

 private:
  std::unique_ptr<NetworkImpl> impl_;
};

// Float inference of `model` layer by layer (running statistics, no dropout, no fusion),
// calling observe(layer_index, the layer's output for the whole batch) after each layer
// of the spec: the hook a quantizer calibrates activation ranges on.
void ObserveLayerOutputs(const Model& model, const Tensor& images, int threads,
                         const std::function<void(int layer, std::span<const float> output)>& observe);

}  // namespace nanotune::nn
