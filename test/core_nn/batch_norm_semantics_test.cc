// BatchNorm2d's two PyTorch semantics on tensors small enough to work out by hand.
#include <cmath>

#include <gtest/gtest.h>

#include "core/nn/internal/batch_norm.h"

namespace nanotune::nn {
namespace {

// One channel, batch 2, 1x2 pixels: values 1, 2 (sample 0) and 3, 4 (sample 1).
struct Fixture {
  ModelSpec spec = ModelSpecBuilder("bn", {1, 1, 2}).BatchNorm2d("bn").Build();
  LayerParameters params;
  BatchActivation x{2, {1, 1, 2}};
  Fixture() {
    params.weight = Tensor(Shape{1, 1, 1, 1}, 2.0f);      // gamma
    params.bias = Tensor(Shape{1, 1, 1, 1}, 0.5f);        // beta
    params.running_mean = Tensor(Shape{1, 1, 1, 1}, 1.0f);
    params.running_var = Tensor(Shape{1, 1, 1, 1}, 4.0f);
    const float values[] = {1, 2, 3, 4};
    std::copy(values, values + 4, x.data());
  }
};

TEST(BatchNormSemanticsTest, BatchStatisticsNormaliseAndUpdateRunningStatistics) {
  Fixture f;
  BatchNorm2d bn(f.spec.layers[0], &f.params);
  BatchActivation y;
  bn.Forward(f.x, &y, {.training = true, .batch_norm = BatchNormMode::kBatchStatistics});
  // mean 2.5, biased variance ((1.5^2 + 0.5^2) * 2) / 4 = 1.25, unbiased 5/3.
  const double invstd = 1.0 / std::sqrt(1.25 + 1e-5);
  const double expected[] = {-1.5, -0.5, 0.5, 1.5};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(y.data()[i], 2.0 * expected[i] * invstd + 0.5, 1e-6);
  // momentum 0.1: 0.9 * old + 0.1 * batch
  EXPECT_NEAR(f.params.running_mean[0], 0.9 * 1.0 + 0.1 * 2.5, 1e-6);
  EXPECT_NEAR(f.params.running_var[0], 0.9 * 4.0 + 0.1 * (5.0 / 3.0), 1e-6);
}

TEST(BatchNormSemanticsTest, RunningStatisticsOnlyNormaliseAndLeaveThemUnchanged) {
  Fixture f;
  BatchNorm2d bn(f.spec.layers[0], &f.params);
  BatchActivation y;
  bn.Forward(f.x, &y, {.training = true, .batch_norm = BatchNormMode::kRunningStatistics});
  // (x - 1) / sqrt(4 + 1e-5) * 2 + 0.5
  const double scale = 2.0 / std::sqrt(4.0 + 1e-5);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(y.data()[i], (i + 1 - 1.0) * scale + 0.5, 1e-6);
  EXPECT_EQ(f.params.running_mean[0], 1.0f);
  EXPECT_EQ(f.params.running_var[0], 4.0f);
}

TEST(BatchNormSemanticsTest, BatchStatisticsWithoutTrainingDoNotTouchRunningStatistics) {
  Fixture f;
  BatchNorm2d bn(f.spec.layers[0], &f.params);
  BatchActivation y;
  bn.Forward(f.x, &y, {.training = false, .batch_norm = BatchNormMode::kBatchStatistics});
  EXPECT_EQ(f.params.running_mean[0], 1.0f);
  EXPECT_EQ(f.params.running_var[0], 4.0f);
}

TEST(BatchNormSemanticsTest, BatchStatisticsNeedMoreThanOneValue) {
  Fixture f;
  const ModelSpec single = ModelSpecBuilder("bn", {1, 1, 1}).BatchNorm2d("bn").Build();
  BatchNorm2d bn(single.layers[0], &f.params);
  BatchActivation x(1, {1, 1, 1}), y;
  x.data()[0] = 3.0f;
  try {
    bn.Forward(x, &y, {.training = true, .batch_norm = BatchNormMode::kBatchStatistics});
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("more than one value"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanotune::nn
