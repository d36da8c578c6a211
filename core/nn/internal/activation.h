#pragma once
// Activations inside the network are channel-major (C, N, H, W): one channel's
// values for the whole batch are contiguous. A convolution over the batch is then
// one GEMM per chunk of samples (output columns = samples x pixels), and batch-norm
// statistics are contiguous reductions. A vector feature (after Flatten) is the
// special case H = W = 1, i.e. feature-major (F, N).

#include <cstdint>

#include "core/nn/model_spec.h"
#include "core/nn/tensor.h"

namespace nanotune::nn {

class BatchActivation {
 public:
  BatchActivation() = default;
  BatchActivation(int batch, FeatureShape shape) { Resize(batch, shape); }

  void Resize(int batch, FeatureShape shape) {
    batch_ = batch;
    shape_ = shape;
    data_.resize(int64_t{batch} * shape.count());
  }

  int batch() const { return batch_; }
  const FeatureShape& shape() const { return shape_; }
  int64_t pixels() const { return int64_t{shape_.h} * shape_.w; }
  // Values of one channel over the whole batch: batch() x pixels().
  int64_t per_channel() const { return batch_ * pixels(); }
  int64_t size() const { return static_cast<int64_t>(data_.size()); }
  int64_t bytes() const { return size() * static_cast<int64_t>(sizeof(float)); }

  float* data() { return data_.data(); }
  const float* data() const { return data_.data(); }
  float* channel(int c) { return data_.data() + c * per_channel(); }
  const float* channel(int c) const { return data_.data() + c * per_channel(); }
  void SetZero() { std::fill(data_.begin(), data_.end(), 0.0f); }

 private:
  int batch_ = 0;
  FeatureShape shape_;
  Tensor::Storage data_;
};

// NCHW tensor [N, C, H, W] <-> channel-major activation.
void ToChannelMajor(const Tensor& nchw, BatchActivation* out, int threads = 1);
Tensor FromChannelMajor(const BatchActivation& activation);

}  // namespace nanotune::nn
