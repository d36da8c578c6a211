// Dropout drops at its rate: over n elements the dropped count is Binomial(n, p), so
// it lies within 5 standard deviations of n p (a false failure has probability ~6e-7),
// and the kept ones are scaled by 1 / (1 - p) as in PyTorch.
#include <cmath>

#include <gtest/gtest.h>

#include "core/nn/internal/simple_layers.h"

namespace nanotune::nn {
namespace {

TEST(DropoutTest, DropsAtItsRateAndScalesTheRest) {
  for (const float p : {0.1f, 0.5f, 0.8f}) {
    LayerSpec spec{.kind = LayerKind::kDropout, .name = "d", .input = {1920, 1, 1}, .output = {1920, 1, 1},
                   .dropout_p = p};
    Dropout dropout(spec);
    BatchActivation x(32, spec.input), y;
    for (int64_t i = 0; i < x.size(); ++i) x.data()[i] = 1.0f + static_cast<float>(i % 7);
    int64_t dropped = 0, n = 0;
    for (uint64_t step = 0; step < 4; ++step) {
      const LayerContext ctx{.training = true, .dropout = true, .dropout_seed = 11, .step = step};
      dropout.Forward(x, &y, ctx);
      for (int64_t i = 0; i < y.size(); ++i, ++n) {
        if (y.data()[i] == 0.0f) {
          ++dropped;
        } else {
          ASSERT_FLOAT_EQ(y.data()[i], x.data()[i] / (1.0f - p));
        }
      }
    }
    const double mean = n * p, sigma = std::sqrt(n * p * (1.0 - p));
    EXPECT_NEAR(static_cast<double>(dropped), mean, 5 * sigma) << "p = " << p << ", n = " << n;
  }
}

TEST(DropoutTest, MasksDifferBetweenStepsAndNothingIsDroppedOutsideTraining) {
  LayerSpec spec{.kind = LayerKind::kDropout, .name = "d", .input = {256, 1, 1}, .output = {256, 1, 1},
                 .dropout_p = 0.5f};
  Dropout dropout(spec);
  BatchActivation x(4, spec.input), a, b;
  for (int64_t i = 0; i < x.size(); ++i) x.data()[i] = 1.0f;
  dropout.Forward(x, &a, {.training = true, .dropout = true, .dropout_seed = 3, .step = 0});
  dropout.Forward(x, &b, {.training = true, .dropout = true, .dropout_seed = 3, .step = 1});
  int same = 0;
  for (int64_t i = 0; i < a.size(); ++i) same += (a.data()[i] == 0.0f) == (b.data()[i] == 0.0f);
  EXPECT_LT(same, a.size() * 3 / 4);  // two independent masks agree on about half
  dropout.Forward(x, &a, {.training = false, .dropout = true});
  for (int64_t i = 0; i < a.size(); ++i) ASSERT_EQ(a.data()[i], 1.0f);
}

}  // namespace
}  // namespace nanotune::nn
