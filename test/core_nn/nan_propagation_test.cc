// ONNX and PyTorch define Relu(NaN) = NaN: a NaN must reach the output, where the
// commands refuse it, instead of being silently replaced by 0.
#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/nn/internal/simple_layers.h"

namespace nanotune::nn {
namespace {

TEST(NanPropagationTest, ReluKeepsNanAndClampsOnlyNegatives) {
  LayerSpec spec{.kind = LayerKind::kReLU, .name = "r", .input = {1, 1, 4}, .output = {1, 1, 4}};
  ReLU relu(spec);
  BatchActivation x(1, spec.input), y;
  x.data()[0] = std::numeric_limits<float>::quiet_NaN();
  x.data()[1] = -2.0f;
  x.data()[2] = 3.0f;
  x.data()[3] = -std::numeric_limits<float>::infinity();
  relu.Forward(x, &y, {});
  EXPECT_TRUE(std::isnan(y.data()[0]));
  EXPECT_EQ(y.data()[1], 0.0f);
  EXPECT_EQ(y.data()[2], 3.0f);
  EXPECT_EQ(y.data()[3], 0.0f);
}

}  // namespace
}  // namespace nanotune::nn
