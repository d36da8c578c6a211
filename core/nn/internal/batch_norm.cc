#include "core/nn/internal/batch_norm.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>
#include <string>

#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/mask_kernels.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/pool_rows.h"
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

bool BatchNorm2d::CanFuseMaxPool(const LayerSpec& pool) const {
  const FeatureShape in = pool.input, out = pool.output;
  // The direct conv's 2x2 / stride-2 windows (CanFuseMaxPool), tiling this layer's output.
  return nn::CanFuseMaxPool(pool) && in == spec_.output && in.h == 2 * out.h && in.w == 2 * out.w &&
         out.w <= kMaxPoolRow;
}

void BatchNorm2d::set_fused_max_pool(const LayerSpec& pool) {
  assert(fused_relu_ && CanFuseMaxPool(pool));
  pool_ = pool;
}

void BatchNorm2d::ChannelStatistics(int c, const float* x, int64_t m, bool training) {
  if (mode_ == BatchNormMode::kRunningStatistics) {
    mean_[c] = params_->running_mean[c];
    invstd_[c] = 1.0f / std::sqrt(params_->running_var[c] + kBatchNormEps);
    return;
  }
  // Statistics in double, two passes: accurate, and the order is fixed.
  const double mean = Sum(x, m) / m;
  const double sq = SumSquaredDeviations(x, static_cast<float>(mean), m);
  mean_[c] = static_cast<float>(mean);
  invstd_[c] = static_cast<float>(1.0 / std::sqrt(sq / m + kBatchNormEps));
  if (training) {
    float& rm = params_->running_mean[c];
    float& rv = params_->running_var[c];
    rm = (1.0f - kBatchNormMomentum) * rm + kBatchNormMomentum * static_cast<float>(mean);
    rv = (1.0f - kBatchNormMomentum) * rv + kBatchNormMomentum * static_cast<float>(sq / (m - 1));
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
  mean_.resize(channels);
  invstd_.resize(channels);
  if (pool_) {
    PooledForward(x, y, ctx);
    return;
  }
  y->Resize(x.batch(), x.shape());
  const bool keep_mask = fused_relu_ && ctx.training && needs_.any();
  if (keep_mask) {
    relu_mask_.Resize(channels, m, 1);
  } else {
    relu_mask_.Clear();
  }
  const KernelTable& kernels = Kernels();
  ParallelFor(channels, ctx.threads, [&](int64_t c) {
    ChannelStatistics(static_cast<int>(c), x.channel(c), m, ctx.training);
    const float scale = params_->weight[c] * invstd_[c];
    const float shift = params_->bias[c] - mean_[c] * scale;
    // Block by block, so that the mask reads the outputs while they are in cache.
    for (int64_t i = 0; i < m; i += kReductionBlock) {
      const int64_t len = std::min(kReductionBlock, m - i);
      kernels.affine(x.channel(c) + i, scale, shift, fused_relu_, len, y->channel(c) + i);
      if (keep_mask) PackPositive(y->channel(c) + i, len, relu_mask_.row(c) + i / 64);
    }
  });
}

bool BatchNorm2d::TakesSamples(BatchNormMode mode) const {
  // Sample n's codes and ReLU bits then start on a word of their channel's rows.
  return pool_ && mode == BatchNormMode::kRunningStatistics && pool_->output.h * pool_->output.w % 64 == 0;
}

void BatchNorm2d::PreparePooledForward(int batch, BatchActivation* y, const LayerContext& ctx) {
  const int channels = spec_.input.c;
  y->Resize(batch, pool_->output);
  keep_codes_ = ctx.training && needs_.any();
  keep_x_ = keep_codes_ && (needs_.weight_grad || (needs_.input_grad && mode_ == BatchNormMode::kBatchStatistics));
  if (keep_codes_) {
    relu_mask_.Resize(channels, y->per_channel(), 1);
    argmax_.Resize(channels, y->per_channel(), 2);
  } else {
    relu_mask_.Clear();
    argmax_.Clear();
  }
  x_at_max_ = BatchActivation();
  if (keep_x_) x_at_max_.Resize(batch, pool_->output);
}

void BatchNorm2d::PoolSample(int c, int n, const float* x, BatchActivation* y, PackedBits::Writer* indices) {
  const FeatureShape in = spec_.input, out = pool_->output;
  const float scale = params_->weight[c] * invstd_[c];
  const float shift = params_->bias[c] - mean_[c] * scale;
  const KernelTable& kernels = Kernels();
  for (int oh = 0; oh < out.h; ++oh) {
    const float* r0 = x + int64_t{2 * oh} * in.w;
    const int64_t o = n * y->pixels() + int64_t{oh} * out.w;
    AffineMaxPool2x2Row(kernels, r0, r0 + in.w, scale, shift, out.w, y->channel(c) + o,
                        keep_x_ ? x_at_max_.channel(c) + o : nullptr, keep_codes_ ? indices : nullptr);
  }
}

void BatchNorm2d::ClampMaxima(int c, int64_t begin, int64_t count, BatchActivation* y) {
  // The ReLU of a window's maximum is the maximum of its ReLUs.
  float* const maxima = y->channel(c);
  for (int64_t i = begin; i < begin + count; i += kReductionBlock) {
    const int64_t len = std::min(kReductionBlock, begin + count - i);
    if (keep_codes_) PackPositive(maxima + i, len, relu_mask_.row(c) + i / 64);
    for (int64_t j = i; j < i + len; ++j) maxima[j] = maxima[j] < 0.0f ? 0.0f : maxima[j];
  }
}

void BatchNorm2d::PooledForward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  PreparePooledForward(x.batch(), y, ctx);
  ParallelFor(spec_.input.c, ctx.threads, [&](int64_t c) {
    ChannelStatistics(static_cast<int>(c), x.channel(c), x.per_channel(), ctx.training);
    PackedBits::Writer indices(keep_codes_ ? argmax_.row(c) : nullptr, 2);
    for (int n = 0; n < x.batch(); ++n) PoolSample(static_cast<int>(c), n, x.channel(c) + n * x.pixels(), y, &indices);
    if (keep_codes_) indices.Flush();
    ClampMaxima(static_cast<int>(c), 0, y->per_channel(), y);
  });
}

void BatchNorm2d::BeginForwardBySample(int batch, BatchActivation* y, const LayerContext& ctx) {
  assert(TakesSamples(ctx.batch_norm));
  mode_ = ctx.batch_norm;
  mean_.resize(spec_.input.c);
  invstd_.resize(spec_.input.c);
  for (int c = 0; c < spec_.input.c; ++c) ChannelStatistics(c, nullptr, 0, ctx.training);
  PreparePooledForward(batch, y, ctx);
}

void BatchNorm2d::ForwardSample(int n, const float* x, int64_t channel_stride, BatchActivation* y) {
  const int64_t pooled = y->pixels();
  for (int c = 0; c < spec_.input.c; ++c) {
    PackedBits::Writer indices(keep_codes_ ? argmax_.row(c) + n * pooled * 2 / 64 : nullptr, 2);
    PoolSample(c, n, x + c * channel_stride, y, &indices);
    ClampMaxima(c, n * pooled, pooled, y);
  }
}

void BatchNorm2d::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                           const LayerContext& ctx) {
  GradientsAndSums(x, dy, dx, ctx, false);
}

void BatchNorm2d::BackwardBySample(const BatchActivation& dy, const LayerContext& ctx) {
  static const BatchActivation kNone;
  GradientsAndSums(kNone, dy, nullptr, ctx, true);
}

void BatchNorm2d::InputGradientSample(int n, float* dx, int64_t channel_stride) const {
  const FeatureShape out = pool_->output;
  const int64_t pooled = int64_t{out.h} * out.w;
  for (int c = 0; c < spec_.input.c; ++c) {
    PackedBits::Reader indices(argmax_.row(c) + n * pooled * 2 / 64, 2);
    ScatterSample(&indices, pooled_grad_.channel(c) + n * pooled, dx + c * channel_stride);
  }
}

void BatchNorm2d::ScatterSample(PackedBits::Reader* indices, const float* g, float* dx) const {
  const FeatureShape in = spec_.input, out = pool_->output;
  const KernelTable& kernels = Kernels();
  for (int oh = 0; oh < out.h; ++oh) {
    float* r0 = dx + int64_t{2 * oh} * in.w;
    MaxPool2x2RowBackward(kernels, indices, g + int64_t{oh} * out.w, out.w, r0, r0 + in.w);
  }
}

void BatchNorm2d::GradientsAndSums(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                                   const LayerContext& ctx, bool by_sample) {
  const int channels = spec_.input.c;
  const int64_t m = int64_t{dy.batch()} * spec_.input.h * spec_.input.w;  // values per channel
  const bool batch_stats = mode_ == BatchNormMode::kBatchStatistics;
  // by_sample: the input gradient goes out later, sample by sample (InputGradientSample).
  const bool input_grad = needs_.input_grad && (dx != nullptr || by_sample);
  const bool need_xhat = needs_.weight_grad || (input_grad && batch_stats);
  // The upstream gradient g is nonzero only where x_g is x (with a fused pool: at the
  // windows' maxima).
  const BatchActivation& x_g = pool_ ? x_at_max_ : x;
  assert(mode_ == training_mode_ && "training forward used other statistics than configured");
  assert((!by_sample || TakesSamples(mode_)) && "sample by sample needs a fused pool and running statistics");
  assert((!need_xhat || x_g.size() == dy.size()) && "backward needs the forward input");
  assert((!input_grad || !batch_stats || x.per_channel() == m) && "backward needs the forward input");
  // The masked g goes into dx when there is one and no pool, else into scratch.
  BatchActivation scratch;
  BatchActivation* g_buffer = pool_ ? &pooled_grad_ : input_grad ? dx : &scratch;
  g_buffer->Resize(dy.batch(), dy.shape());
  const bool write_dx = input_grad && !by_sample;
  if (pool_ && write_dx) dx->Resize(dy.batch(), spec_.input);
  const int64_t g_count = g_buffer->per_channel();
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
    for (int64_t i = 0; i < g_count; i += kReductionBlock) {
      const int64_t len = std::min(kReductionBlock, g_count - i);
      if (fused_relu_) {
        ApplyMask(relu_mask_.row(c) + i / 64, dy.channel(c) + i, 1.0f, len, g + i);
      } else {
        std::copy(dy.channel(c) + i, dy.channel(c) + i + len, g + i);
      }
      sum_g += Sum(g + i, len);
      if (need_xhat) sum_g_dev += SumProductDeviations(g + i, x_g.channel(c) + i, mean, len);
      if (input_grad && !batch_stats) kernels.scale(scale, len, g + i);
    }
    const double sum_g_xhat = sum_g_dev * invstd;
    if (needs_.bias_grad) bias_grad_[c] = static_cast<float>(sum_g);
    if (needs_.weight_grad) weight_grad_[c] = static_cast<float>(sum_g_xhat);
    if (!write_dx) return;
    if (pool_) {
      PackedBits::Reader indices(argmax_.row(c), 2);
      for (int n = 0; n < dy.batch(); ++n) {
        ScatterSample(&indices, g + n * dy.pixels(), dx->channel(c) + n * dx->pixels());
      }
    }
    if (!batch_stats) return;
    const float mean_g = static_cast<float>(sum_g / m);
    const float mean_g_xhat = static_cast<float>(sum_g_xhat / m);
    kernels.batch_norm_input_grad({x.channel(c), m, mean, invstd, scale, mean_g, mean_g_xhat}, dx->channel(c));
  });
}

int64_t BatchNorm2d::kept_bytes() const {
  if (!needs_.any()) return 0;
  return relu_mask_.bytes() + argmax_.bytes() + x_at_max_.bytes() +
         static_cast<int64_t>((mean_.size() + invstd_.size()) * sizeof(float));
}

}  // namespace nanotune::nn
