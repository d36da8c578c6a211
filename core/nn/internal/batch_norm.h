#pragma once
// BatchNorm2d with both PyTorch semantics (see BatchNormMode): batch statistics
// with a running-statistics update (momentum 0.1, unbiased running variance,
// eps 1e-5), or running statistics only. A following ReLU can be fused in
// (set_fused_relu): the layer then outputs max(0, bn(x)) and keeps the ReLU mask
// as bits, and Backward takes dL/d(relu output).

#include <vector>

#include "core/nn/internal/layer.h"
#include "core/nn/internal/packed_bits.h"

namespace nanotune::nn {

inline constexpr float kBatchNormMomentum = 0.1f;

class BatchNorm2d : public Layer {
 public:
  BatchNorm2d(const LayerSpec& spec, LayerParameters* params);

  void set_fused_relu(bool fused) { fused_relu_ = fused; }
  // The statistics training forwards will use; decides what backward must read.
  void set_training_mode(BatchNormMode mode) { training_mode_ = mode; }
  bool fused_relu() const { return fused_relu_; }

  // x is needed for the gamma gradient, and for any input gradient under batch
  // statistics (the normalisation itself depends on x there).
  bool backward_reads_input() const override {
    return needs_.weight_grad || (needs_.input_grad && training_mode_ == BatchNormMode::kBatchStatistics);
  }
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override;

  // Per-channel y = scale * x + shift under running statistics (for folding into a conv).
  void RunningAffine(std::vector<float>* scale, std::vector<float>* shift) const;

 private:
  bool fused_relu_ = false;
  BatchNormMode training_mode_ = BatchNormMode::kRunningStatistics;
  BatchNormMode mode_ = BatchNormMode::kRunningStatistics;  // of the last forward
  std::vector<float> mean_;    // statistics used by the last forward
  std::vector<float> invstd_;
  PackedBits relu_mask_;
};

}  // namespace nanotune::nn
