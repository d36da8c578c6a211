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

// Runs fixed-point Adam and the float path's Adam side by side for 400 steps on 64
// parameters (master unit 2^-20, lr 1e-3). Element i's gradient is size(i) times a
// per-parameter mean plus unit noise, shrinking 100x over the run; the integer path
// reads it at exponent grad_exp. Returns the largest |difference| of the elements
// `compared` accepts, over all steps.
template <typename Size, typename Compared>
double WorstDistanceToFloatAdam(uint64_t seed, Size size, int grad_exp, Compared compared) {
  constexpr int kParams = 64, kSteps = 400;
  constexpr int kUnitExp = -20;
  const double lr = 1e-3;
  std::mt19937_64 rng(seed);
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
    const double scale = std::pow(0.01, static_cast<double>(t) / kSteps);
    std::vector<int64_t> g(kParams);
    for (int i = 0; i < kParams; ++i) {
      const float gf = static_cast<float>(size(i) * scale * (mean[i] + noise(rng)));
      grad[i] = gf;
      g[i] = std::llround(std::ldexp(static_cast<double>(gf), -grad_exp));
    }
    adam.Step(master, {g, grad_exp}, rates);
    reference.Step({{"p", &value, &grad}});
    for (int i = 0; i < kParams; ++i) {
      if (compared(i)) worst = std::max(worst, std::abs(std::ldexp(master[i], kUnitExp) - value[i]));
    }
  }
  EXPECT_EQ(adam.steps(), kSteps);
  return worst;
}

TEST(FixedPointAdam, TracksFloatAdam) {
  const double worst = WorstDistanceToFloatAdam(
      21, [](int) { return 1.0; }, -24, [](int) { return true; });
  // Each run travels up to lr x steps = 0.4; the two stay within 0.025% of that
  // (measured 1.4e-5: Q30 betas, the +1 in place of eps, Q16 ratios).
  RecordProperty("worst_abs_difference", std::to_string(worst));
  EXPECT_LT(worst, 1e-4);
}

TEST(FixedPointAdam, TracksFloatAdamOnSmallElementsOfATensor) {
  // Adam steps every element by about lr whatever its gradient's size, so an element
  // whose gradients are 2^-13 of the tensor's largest (one element here; conv layers'
  // gradients span as much) must still get its own bits after the reference exponent
  // is fixed on the first step's largest.
  const double worst = WorstDistanceToFloatAdam(
      5, [](int i) { return i == 0 ? 8.0 : std::ldexp(1.0, -10); }, -40, [](int i) { return i > 0; });
  // The small elements travel up to 0.4 like the large one. With the reference at
  // 2^20 (their gradients down to a few units by the end, where rounding and the +1
  // in place of eps distort m / sqrt(v)) they drifted 0.006 from float Adam; at 2^23,
  // 1.1e-4.
  RecordProperty("worst_abs_difference", std::to_string(worst));
  EXPECT_LT(worst, 1e-3);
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
