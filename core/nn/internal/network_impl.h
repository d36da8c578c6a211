#pragma once
// The float network's state and kernels behind nn::Network (core/nn/network.h): the
// layers, the fused inference path and the buffers kept for the backward pass.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/nn/internal/activation.h"
#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/layer.h"
#include "core/nn/network.h"

namespace nanotune::nn {

class NetworkImpl {
 public:
  explicit NetworkImpl(Model model);  // throws std::invalid_argument on inconsistent shapes

  const Model& model() const { return model_; }
  const ModelSpec& spec() const { return model_.spec; }
  void set_threads(int threads);
  int threads() const { return threads_; }

  // Inference: images [N, c, h, w] as the spec's input (pixel values as floats) ->
  // outputs [N, out]. Running-statistics batch norm, no dropout.
  Tensor Predict(const Tensor& images);

  void ConfigureTraining(const TrainingConfig& config);
  const TrainingConfig& training_config() const { return config_; }
  // Training forward at training step `step` (mixes into the dropout mask).
  Tensor TrainingForward(const Tensor& images, uint64_t step);
  // dL/doutputs [N, out] of the last TrainingForward -> gradients of the trained parameters.
  void Backward(const Tensor& output_grad);
  std::vector<TrainedParameter> TrainedParameters();

  // Bytes kept by the last TrainingForward for the backward pass, per frame.
  double KeptBytesPerFrame() const;

 private:
  struct Step {
    int layer;              // index into layers_ / spec.layers
    bool keep_output;       // the next step's backward reads this output
  };
  void CheckInput(const Tensor& images) const;
  // The inference path (folded batch norm, fused kernels) over steps [0, end_step);
  // the result lives in the inference buffers until the next call.
  BatchActivation& RunInference(const Tensor& images, size_t end_step);
  LayerContext Context(bool training, uint64_t step) const;
  // Whether step s (a conv) hands its output to step s + 1 (a batch norm with a fused
  // pool) sample by sample in the training forward, and takes its output gradient
  // back so in the backward: the 48x80 map of features.0 then never goes to memory.
  bool RunsBySample(size_t s) const;

  Model model_;
  std::vector<std::unique_ptr<Layer>> layers_;
  std::vector<Step> steps_;  // execution order; a ReLU and max-pool fused into a BatchNorm are absent
  int threads_ = 1;
  TrainingConfig config_;
  int first_backward_step_ = -1;  // backward runs steps_[last .. first_backward_step_]
  bool keep_input_ = false;
  size_t frozen_prefix_end_ = 0;  // training forward runs steps [0, this) as inference

  // Training-forward state.
  int batch_ = 0;
  BatchActivation input_;
  std::vector<BatchActivation> kept_;  // per step, allocated only when keep_output
  BatchActivation scratch_[2];
  BatchActivation grad_[2];

  // Inference state. A conv's weights are packed for the direct kernels at the first
  // Predict, and again after TrainedParameters() (the only way to change them) handed
  // them out: frozen layers are packed once, not at every training step.
  std::vector<bool> repack_;                             // per layer
  std::vector<PackedConvWeights> packed_;                // per layer; empty unless a conv
  std::vector<PixelMajorActivation> predict_pixel_major_;  // per step output (+ the input)
  BatchActivation predict_channel_major_[2];
  std::vector<float> predict_scale_, predict_shift_;
};

}  // namespace nanotune::nn
