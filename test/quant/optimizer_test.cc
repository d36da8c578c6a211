// Fixed-point Adam against the float path's Adam (core/train/optimizer.h) on the
// same gradient sequence, and SGD with a power-of-two learning rate.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/train/optimizer.h"
#include "quant/int/optimizer.h"

namespace nanotune::quant {
namespace {

TEST(FixedPointSgd, PowerOfTwoStep) {
  std::vector<int32_t> master = {1000, -1000, 0};
  const std::vector<int64_t> g = {96, -96, 1};
  // gradient exponent -2 (24, -24, 0.25), lr 2^-3: steps 3, -3, 0.03125 -> 0
  SgdStep(master, {g, -2}, -3);
  EXPECT_EQ(master, (std::vector<int32_t>{997, -997, 0}));
}

TEST(FixedPointAdam, TracksFloatAdam) {
  constexpr int kParams = 64, kSteps = 400;
  constexpr int kUnitExp = -20;  // master unit 2^-20
  const double lr = 1e-3;
  std::mt19937_64 rng(21);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<double> mean(kParams);
  for (double& m : mean) m = noise(rng) * 0.3;

  std::vector<int32_t> master(kParams, 0);
  LearningRates rates{{static_cast<int64_t>(std::llround(lr * std::ldexp(1.0, -kUnitExp + 16)))}, kParams};
  FixedPointAdam adam;
  nn::Tensor value(nn::Shape{kParams, 1, 1, 1}, 0.0f), grad(nn::Shape{kParams, 1, 1, 1}, 0.0f);
  train::Adam reference(train::AdamOptions{.lr = lr});
  double worst = 0;
  for (int t = 0; t < kSteps; ++t) {
    // Gradients shrink 100x over the run and change sign around a per-parameter mean.
    const double scale = std::pow(0.01, static_cast<double>(t) / kSteps);
    std::vector<int64_t> g(kParams);
    for (int i = 0; i < kParams; ++i) {
      const float gf = static_cast<float>(scale * (mean[i] + noise(rng)));
      grad[i] = gf;
      g[i] = std::llround(std::ldexp(static_cast<double>(gf), 24));  // exponent -24
    }
    adam.Step(master, {g, -24}, rates);
    reference.Step({{"p", &value, &grad}});
    for (int i = 0; i < kParams; ++i) worst = std::max(worst, std::abs(std::ldexp(master[i], kUnitExp) - value[i]));
  }
  // Each run travels up to lr x steps = 0.4; the two stay within 0.025% of that
  // (measured 1.4e-5: Q30 betas, the +1 in place of eps, Q16 ratios).
  RecordProperty("worst_abs_difference", std::to_string(worst));
  EXPECT_LT(worst, 1e-4);
  EXPECT_EQ(adam.steps(), kSteps);
}

TEST(FixedPointAdam, LearningRatePerRow) {
  // Two rows of two parameters, the second row's rate 4x: its first step is 4x larger.
  std::vector<int32_t> master(4, 0);
  const std::vector<int64_t> g = {1000, 1000, 1000, 1000};
  FixedPointAdam adam;
  adam.Step(master, {g, 0}, LearningRates{{int64_t{100} << 16, int64_t{400} << 16}, 2});
  // Step 1: mhat = g, vhat = g^2, ratio ~ 1: update = lr.
  EXPECT_NEAR(master[0], -100, 1);
  EXPECT_NEAR(master[2], -400, 1);
  EXPECT_EQ(master[0], master[1]);
}

}  // namespace
}  // namespace nanotune::quant
