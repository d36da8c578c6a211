#pragma once
// BatchNorm2d with both PyTorch semantics (see BatchNormMode): batch statistics
// with a running-statistics update (momentum 0.1, unbiased running variance,
// eps 1e-5), or running statistics only. A following ReLU can be fused in
// (set_fused_relu): the layer then outputs max(0, bn(x)) and keeps the ReLU mask
// as bits, and Backward takes dL/d(relu output). So can a 2x2 max-pool after the
// ReLU (set_fused_max_pool): see there.

#include <optional>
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

  // Whether `pool`, after this layer's fused ReLU, can run inside it: 2x2 windows at
  // stride 2 that tile this layer's output.
  bool CanFuseMaxPool(const LayerSpec& pool) const;
  // Fuses that max-pool (needs fused_relu() and CanFuseMaxPool(pool)): the layer then
  // outputs the pooled map and Backward takes dL/d(pool output). The gradient of the
  // normalised values is zero but at each window's argmax, so the layer keeps, per
  // window, its argmax, whether its maximum is positive, and the input x there: the
  // parameter gradients need no more, and under running statistics neither does the
  // input gradient, so the full-size input is not kept. The 48x80 map of the first
  // block is then read once in the forward and written once in the backward (and,
  // sample by sample, not at all: TakesSamples).
  void set_fused_max_pool(const LayerSpec& pool);
  const LayerSpec* fused_max_pool() const { return pool_ ? &*pool_ : nullptr; }

  // With a fused pool under running statistics (and windows per sample that fill
  // whole 64-bit words of the kept codes), the training forward can take its input
  // and the backward hand out its input gradient sample by sample, so that the conv in
  // front passes them while they are in cache (Conv2d::ForwardBySample): the network's
  // largest map then never goes through memory. Same results as Forward and Backward.
  bool TakesSamples(BatchNormMode mode) const;
  // Forward: Begin once, then ForwardSample for each sample n (from any thread; x is
  // sample n's input, channel c at x + c * channel_stride).
  void BeginForwardBySample(int batch, BatchActivation* y, const LayerContext& ctx);
  void ForwardSample(int n, const float* x, int64_t channel_stride, BatchActivation* y);
  // Backward: the parameter gradients, then InputGradientSample for each sample n
  // (from any thread).
  void BackwardBySample(const BatchActivation& dy, const LayerContext& ctx);
  void InputGradientSample(int n, float* dx, int64_t channel_stride) const;

  // x is needed for the gamma gradient, and for any input gradient under batch
  // statistics (the normalisation itself depends on x there).
  bool backward_reads_input() const override {
    const bool batch_input_grad = needs_.input_grad && training_mode_ == BatchNormMode::kBatchStatistics;
    return batch_input_grad || (needs_.weight_grad && !pool_);
  }
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override;

  // Per-channel y = scale * x + shift under running statistics (for folding into a conv).
  void RunningAffine(std::vector<float>* scale, std::vector<float>* shift) const;

 private:
  // Sets mean_[c] and invstd_[c] for the forward's mode (and updates the running
  // statistics when training on batch statistics).
  void ChannelStatistics(int c, const float* x, int64_t m, bool training);
  void PooledForward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx);
  // With pool_: sizes y and what the forward keeps for `batch` samples.
  void PreparePooledForward(int batch, BatchActivation* y, const LayerContext& ctx);
  // Sample n of channel c (x: its map) -> the window maxima of the normalised values
  // in y (not yet clamped), the input there and the codes.
  void PoolSample(int c, int n, const float* x, BatchActivation* y, PackedBits::Writer* indices);
  // The ReLU of channel c's maxima [begin, begin + count), and their positive bits.
  void ClampMaxima(int c, int64_t begin, int64_t count, BatchActivation* y);
  // One sample of one channel: g (pooled) to the windows' maxima of dx, zero elsewhere.
  void ScatterSample(PackedBits::Reader* indices, const float* g, float* dx) const;
  // Backward; by_sample: the input gradient stays in pooled_grad_ for InputGradientSample.
  void GradientsAndSums(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                        const LayerContext& ctx, bool by_sample);

  bool fused_relu_ = false;
  BatchNormMode training_mode_ = BatchNormMode::kRunningStatistics;
  BatchNormMode mode_ = BatchNormMode::kRunningStatistics;  // of the last forward
  std::vector<float> mean_;    // statistics used by the last forward
  std::vector<float> invstd_;
  PackedBits relu_mask_;        // per output (pooled, with a fused pool)
  std::optional<LayerSpec> pool_;  // the fused max-pool
  bool keep_codes_ = false;     // with pool_: the last forward kept argmax_ and relu_mask_
  bool keep_x_ = false;         // and x_at_max_
  PackedBits argmax_;           // with pool_: per window, kh * 2 + kw of its maximum
  BatchActivation x_at_max_;    // with pool_: per window, the input at its maximum
  BatchActivation pooled_grad_;  // with pool_: backward scratch, the masked dL/d(pool output)
};

}  // namespace nanotune::nn
