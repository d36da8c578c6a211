#include "core/nn/internal/batch_norm.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Core>

#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/mask_kernels.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/reductions.h"

namespace nanotune::nn {

BatchNorm2d::BatchNorm2d(const LayerSpec& spec, LayerParameters* params) : Layer(spec, params) {
  assert(spec.kind == LayerKind::kBatchNorm2d && params != nullptr);
}

void BatchNorm2d::RunningAffine(std::vector<float>* scale, std::vector<float>* shift) const {
  const int channels = spec_.input.c;
  scale->resize(channels);
  shift->resize(channels);
  for (int c = 0; c < channels; ++c) {
    const float invstd = 1.0f / std::sqrt(params_->running_var[c] + kBatchNormEps);
    (*scale)[c] = params_->weight[c] * invstd;
    (*shift)[c] = params_->bias[c] - params_->running_mean[c] * (*scale)[c];
  }
}

void BatchNorm2d::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  const int channels = spec_.input.c;
  const int64_t m = x.per_channel();
  mode_ = ctx.batch_norm;
  if (mode_ == BatchNormMode::kBatchStatistics && m < 2) {
    throw std::invalid_argument(spec_.name + ": batch statistics need more than one value per channel (batch " +
                                std::to_string(x.batch()) + ")");
  }
  y->Resize(x.batch(), x.shape());
  mean_.resize(channels);
  invstd_.resize(channels);
  const bool keep_mask = fused_relu_ && ctx.training && needs_.any();
  if (keep_mask) {
    relu_mask_.Resize(channels, m, 1);
  } else {
    relu_mask_.Clear();
  }
  const KernelTable& kernels = Kernels();
  ParallelFor(channels, ctx.threads, [&](int64_t c) {
    const Eigen::Map<const Eigen::ArrayXf> in(x.channel(c), m);
    Eigen::Map<Eigen::ArrayXf> out(y->channel(c), m);
    if (mode_ == BatchNormMode::kBatchStatistics) {
      // Statistics in double, two passes: accurate, and the order is fixed.
      const double mean = Sum(in.data(), m) / m;
      const double sq = SumSquaredDeviations(in.data(), static_cast<float>(mean), m);
      mean_[c] = static_cast<float>(mean);
      invstd_[c] = static_cast<float>(1.0 / std::sqrt(sq / m + kBatchNormEps));
      if (ctx.training) {
        float& rm = params_->running_mean[c];
        float& rv = params_->running_var[c];
        rm = (1.0f - kBatchNormMomentum) * rm + kBatchNormMomentum * static_cast<float>(mean);
        rv = (1.0f - kBatchNormMomentum) * rv + kBatchNormMomentum * static_cast<float>(sq / (m - 1));
      }
    } else {
      mean_[c] = params_->running_mean[c];
      invstd_[c] = 1.0f / std::sqrt(params_->running_var[c] + kBatchNormEps);
    }
    const float scale = params_->weight[c] * invstd_[c];
    const float shift = params_->bias[c] - mean_[c] * scale;
    // Block by block, so that the mask reads the outputs while they are in cache.
    for (int64_t i = 0; i < m; i += kReductionBlock) {
      const int64_t len = std::min(kReductionBlock, m - i);
      kernels.affine(in.data() + i, scale, shift, fused_relu_, len, out.data() + i);
      if (keep_mask) PackPositive(out.data() + i, len, relu_mask_.row(c) + i / 64);
    }
  });
}

void BatchNorm2d::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                           const LayerContext& ctx) {
  const int channels = spec_.input.c;
  const int64_t m = dy.per_channel();
  const bool batch_stats = mode_ == BatchNormMode::kBatchStatistics;
  const bool input_grad = needs_.input_grad && dx != nullptr;
  const bool need_xhat = needs_.weight_grad || (input_grad && batch_stats);
  assert(mode_ == training_mode_ && "training forward used other statistics than configured");
  assert((!need_xhat || x.size() == dy.size()) && "backward needs the forward input");
  // The masked upstream gradient g goes into dx when there is one, else into scratch.
  BatchActivation scratch;
  BatchActivation* g_buffer = input_grad ? dx : &scratch;
  g_buffer->Resize(dy.batch(), dy.shape());
  if (needs_.weight_grad) weight_grad_.Resize(params_->weight.shape());
  if (needs_.bias_grad) bias_grad_.Resize(params_->bias.shape());
  const KernelTable& kernels = Kernels();
  ParallelFor(channels, ctx.threads, [&](int64_t c) {
    float* const g = g_buffer->channel(c);
    const float mean = mean_[c];
    const float invstd = invstd_[c];
    const float scale = params_->weight[c] * invstd;
    // One pass in blocks of kReductionBlock: the masked gradient, its sums (the block
    // sums the reductions of reductions.h would form, added in the same order) and,
    // with running statistics, dx = scale * g while the block is in cache.
    double sum_g = 0.0, sum_g_dev = 0.0;
    for (int64_t i = 0; i < m; i += kReductionBlock) {
      const int64_t len = std::min(kReductionBlock, m - i);
      if (fused_relu_) {
        ApplyMask(relu_mask_.row(c) + i / 64, dy.channel(c) + i, 1.0f, len, g + i);
      } else {
        std::copy(dy.channel(c) + i, dy.channel(c) + i + len, g + i);
      }
      sum_g += Sum(g + i, len);
      if (need_xhat) sum_g_dev += SumProductDeviations(g + i, x.channel(c) + i, mean, len);
      if (input_grad && !batch_stats) kernels.scale(scale, len, g + i);
    }
    const double sum_g_xhat = sum_g_dev * invstd;
    if (needs_.bias_grad) bias_grad_[c] = static_cast<float>(sum_g);
    if (needs_.weight_grad) weight_grad_[c] = static_cast<float>(sum_g_xhat);
    if (!input_grad || !batch_stats) return;
    const float mean_g = static_cast<float>(sum_g / m);
    const float mean_g_xhat = static_cast<float>(sum_g_xhat / m);
    kernels.batch_norm_input_grad({x.channel(c), m, mean, invstd, scale, mean_g, mean_g_xhat}, g);
  });
}

int64_t BatchNorm2d::kept_bytes() const {
  if (!needs_.any()) return 0;
  return relu_mask_.bytes() + static_cast<int64_t>((mean_.size() + invstd_.size()) * sizeof(float));
}

}  // namespace nanotune::nn
