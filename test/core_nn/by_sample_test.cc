// The first block (features.0-.3: a one-input-channel conv, batch norm with ReLU and a
// 2x2 max-pool) run sample by sample, the conv handing each sample to the batch norm
// (Conv2d::ForwardBySample, BatchNorm2d::ForwardSample and the backward pair), gives
// the same bits as the two layers' own Forward and Backward over the whole batch.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "core/nn/internal/batch_norm.h"
#include "core/nn/internal/conv2d.h"
#include "test/core_nn/test_util.h"

namespace nanotune::nn {
namespace {

struct FirstBlock {
  explicit FirstBlock(const ModelSpec& spec) : model(test_ref::RandomModel(spec, 7)) {
    conv = std::make_unique<Conv2d>(spec.layers[0], &model.layers[0]);
    bn = std::make_unique<BatchNorm2d>(spec.layers[1], &model.layers[1]);
    bn->set_fused_relu(true);
    bn->set_fused_max_pool(spec.layers[3]);
    bn->set_training_mode(BatchNormMode::kRunningStatistics);
    conv->set_backward_needs({.weight_grad = true});
    bn->set_backward_needs({.input_grad = true, .weight_grad = true, .bias_grad = true});
  }
  Model model;
  std::unique_ptr<Conv2d> conv;
  std::unique_ptr<BatchNorm2d> bn;
};

std::vector<float> Values(const float* data, int64_t size) { return std::vector<float>(data, data + size); }

TEST(BySampleTest, FirstBlockGivesTheLayersOwnBits) {
  // 16 x 64 -> conv 8 x 32 -> pool 4 x 16: 64 windows per sample, whole words of codes.
  ModelSpecBuilder b("block", {1, 16, 64});
  b.Conv2d("features.0", 6, 5, 2, 2, false).BatchNorm2d("features.1").ReLU("features.2");
  b.MaxPool2d("features.3", 2, 2);
  const ModelSpec spec = b.Build();
  const int batch = 3;
  for (Isa isa : test_ref::AvailableIsas()) {
    SCOPED_TRACE(IsaName(isa));
    test_ref::ScopedIsa level(isa);
    FirstBlock layers(spec), by_sample(spec);
    if (!by_sample.conv->RunsBySample()) continue;  // no pixel-lane conv at this level
    ASSERT_TRUE(by_sample.bn->TakesSamples(BatchNormMode::kRunningStatistics));
    BatchActivation images, conv_out, pooled, pooled_by_sample;
    ToChannelMajor(test_ref::RandomTensor(Shape{batch, 1, 16, 64}, 5), &images);
    const LayerContext ctx{.threads = 2, .training = true};

    layers.conv->Forward(images, &conv_out, ctx);
    layers.bn->Forward(conv_out, &pooled, ctx);
    by_sample.bn->BeginForwardBySample(batch, &pooled_by_sample, ctx);
    by_sample.conv->ForwardBySample(images, ctx, [&](int n, const float* out, int64_t channel_stride) {
      by_sample.bn->ForwardSample(n, out, channel_stride, &pooled_by_sample);
    });
    ASSERT_EQ(Values(pooled.data(), pooled.size()), Values(pooled_by_sample.data(), pooled_by_sample.size()));
    EXPECT_EQ(layers.bn->kept_bytes(), by_sample.bn->kept_bytes());

    BatchActivation dy, dx;
    ToChannelMajor(test_ref::RandomTensor(Shape{batch, 6, 4, 16}, 9), &dy);
    layers.bn->Backward(conv_out, dy, &dx, ctx);
    layers.conv->Backward(images, dx, nullptr, ctx);
    by_sample.bn->BackwardBySample(dy, ctx);
    by_sample.conv->BackwardBySample(images, batch, [&](int n, float* out, int64_t channel_stride) {
      by_sample.bn->InputGradientSample(n, out, channel_stride);
    }, ctx);
    const Tensor& conv_grad = layers.conv->weight_grad();
    EXPECT_EQ(Values(conv_grad.data(), conv_grad.size()),
              Values(by_sample.conv->weight_grad().data(), by_sample.conv->weight_grad().size()));
    EXPECT_EQ(Values(layers.bn->weight_grad().data(), 6), Values(by_sample.bn->weight_grad().data(), 6));
    EXPECT_EQ(Values(layers.bn->bias_grad().data(), 6), Values(by_sample.bn->bias_grad().data(), 6));
    // And the gradient is not zero (a conv that ignored its producer would pass above
    // only if both were zero).
    float largest = 0.0f;
    for (int64_t i = 0; i < conv_grad.size(); ++i) largest = std::max(largest, std::abs(conv_grad[i]));
    EXPECT_GT(largest, 0.0f);
  }
}

}  // namespace
}  // namespace nanotune::nn
