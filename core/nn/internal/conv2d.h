#pragma once
// 2-D convolution (square kernel, any stride and zero padding, optional bias).
// Above the portable CPU level the forward runs the direct kernels of
// core/nn/internal/conv_kernels.h; so does the backward where it can: the weight
// gradient from pixel-major x and dy when a kernel row's taps fill whole vectors,
// and a stride-1 conv's input gradient as the direct conv of dy with the flipped
// weights. The rest (and the portable level) is im2col + Eigen GEMM per chunk of
// samples (weight gradient: dY col^T; input gradient: col2im(W^T dY)).

#include <cstdint>
#include <functional>
#include <vector>

#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/layer.h"

namespace nanotune::nn {

// y = conv(x) (+ bias) with an optional epilogue. `weight` is [out, in*k*k] row-major.
// Where the forward runs the direct kernels on a pixel-major copy of x with the
// conv's zero border, that copy goes to `padded_input` when it is not null (and is
// left alone otherwise).
void ConvForward(const LayerSpec& spec, const float* weight, const float* bias,
                 const BatchActivation& x, BatchActivation* y, int threads,
                 const ConvEpilogue& epilogue = {}, PixelMajorActivation* padded_input = nullptr);

// A fused consumer of a conv's training-forward output, sample by sample: sample n's
// output, channel c at out + c * channel_stride. Called from the conv's threads.
using SampleConsumer = std::function<void(int n, const float* out, int64_t channel_stride)>;
// A fused producer of a conv's output gradient, sample by sample: writes sample n's
// dL/dy, channel c at dy + c * channel_stride. Called from the conv's threads.
using SampleProducer = std::function<void(int n, float* dy, int64_t channel_stride)>;

class Conv2d : public Layer {
 public:
  Conv2d(const LayerSpec& spec, LayerParameters* params);

  bool backward_reads_input() const override { return needs_.weight_grad && !KeepsPaddedInput(); }
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
  int64_t kept_bytes() const override { return KeepsPaddedInput() ? padded_input_.bytes() : 0; }

  // Whether the training forward can hand its output over sample by sample
  // (ForwardBySample) and the backward take dL/dy so (BackwardBySample): the
  // pixel-lane conv of one input channel (features.0), when its backward needs no
  // more than the weight gradient. The consumer takes each sample while it is in cache.
  bool RunsBySample() const;
  void ForwardBySample(const BatchActivation& x, const LayerContext& ctx, const SampleConsumer& consume);
  void BackwardBySample(const BatchActivation& x, int batch, const SampleProducer& produce, const LayerContext& ctx);

 private:
  // Whether the training forward keeps the pixel-major, zero-bordered copy of x that
  // its direct kernels read, for the direct weight gradient (which reads the same
  // copy), instead of the network keeping x: one layout change of x per step, not two.
  bool KeepsPaddedInput() const;

  PixelMajorActivation padded_input_;
};

}  // namespace nanotune::nn
