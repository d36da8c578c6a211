#pragma once
// 2-D convolution (square kernel, any stride and zero padding, optional bias).
// Above the portable CPU level the forward runs the direct kernels of
// core/nn/internal/conv_kernels.h; so does the backward where it can: the weight
// gradient from pixel-major x and dy when a kernel row's taps fill whole vectors,
// and a stride-1 conv's input gradient as the direct conv of dy with the flipped
// weights. The rest (and the portable level) is im2col + Eigen GEMM per chunk of
// samples (weight gradient: dY col^T; input gradient: col2im(W^T dY)).

#include <vector>

#include "core/nn/internal/layer.h"

namespace nanotune::nn {

// Per-output-channel affine map and ReLU applied as the GEMM result is written:
// y = max(0, scale * conv + shift). Used by inference with batch norm folded in.
struct ConvEpilogue {
  const float* scale = nullptr;  // null: 1
  const float* shift = nullptr;  // null: 0 (the conv bias is added separately)
  bool relu = false;
};

// The per-channel y = scale * conv + shift that `epilogue` and the conv bias (null:
// none) give together, the bias folded into shift, for channels [0, channels).
void FoldEpilogue(const ConvEpilogue& epilogue, const float* bias, int channels, float* scale, float* shift);

// y = conv(x) (+ bias) with an optional epilogue. `weight` is [out, in*k*k] row-major.
void ConvForward(const LayerSpec& spec, const float* weight, const float* bias,
                 const BatchActivation& x, BatchActivation* y, int threads,
                 const ConvEpilogue& epilogue = {});

class Conv2d : public Layer {
 public:
  Conv2d(const LayerSpec& spec, LayerParameters* params);

  bool backward_reads_input() const override { return needs_.weight_grad; }
  void Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) override;
  void Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                const LayerContext& ctx) override;
};

}  // namespace nanotune::nn
