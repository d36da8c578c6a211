// Adam's and SGD's first steps against the update rules written out by hand.
#include <cmath>

#include <gtest/gtest.h>

#include "core/train/optimizer.h"

namespace nanotune::train {
namespace {

struct OneParameter {
  nn::Tensor value{nn::Shape{2, 1, 1, 1}};
  nn::Tensor grad{nn::Shape{2, 1, 1, 1}};
  std::vector<nn::TrainedParameter> list() { return {{"p", &value, &grad}}; }
};

TEST(AdamTest, FirstStepMovesEachValueByLearningRateAgainstItsGradientSign) {
  OneParameter p;
  p.value[0] = 1.0f;
  p.value[1] = -2.0f;
  p.grad[0] = 0.5f;
  p.grad[1] = -3.0f;
  Adam adam;  // lr 1e-3, betas 0.9 / 0.999, eps 1e-8
  adam.Step(p.list());
  // m = 0.1 g, v = 0.001 g^2; m / (1 - 0.9) = g; sqrt(v / (1 - 0.999)) = |g|:
  // the step is lr * g / (|g| + eps).
  EXPECT_NEAR(p.value[0], 1.0 - 1e-3 * 0.5 / (0.5 + 1e-8), 1e-7);
  EXPECT_NEAR(p.value[1], -2.0 + 1e-3 * 3.0 / (3.0 + 1e-8), 1e-7);
}

TEST(AdamTest, SecondStepUsesBiasCorrectedMoments) {
  OneParameter p;
  p.value[0] = 1.0f;
  p.grad[0] = 0.5f;
  Adam adam;
  adam.Step(p.list());
  p.grad[0] = -1.0f;
  adam.Step(p.list());
  // Step 1: m1 = 0.05, v1 = 0.00025, value 1 - 0.001.
  // Step 2: m2 = 0.9 * 0.05 - 0.1 = -0.055; v2 = 0.999 * 0.00025 + 0.001 = 0.00124975;
  // bias corrections 1 - 0.81 = 0.19 and 1 - 0.998001 = 0.001999.
  const double m_hat = -0.055 / 0.19;
  const double v_hat = 0.00124975 / 0.001999;
  const double expected = (1.0 - 1e-3) - 1e-3 * m_hat / (std::sqrt(v_hat) + 1e-8);
  EXPECT_NEAR(p.value[0], expected, 1e-7);
  EXPECT_EQ(adam.state_bytes(), 2 * 2 * 4);  // m and v for 2 floats
}

// PyTorch computes 1 - beta in double and rounds it to float (0.1f, 0.001f); doing it
// in float (1.0f - 0.999f = 0.00099998713f) moves the first step by 6.4e-6 of itself.
TEST(AdamTest, WeighsTheMomentsByOneMinusBetaRoundedFromDouble) {
  OneParameter p;
  p.value[0] = 0.0f;
  p.value[1] = 0.0f;
  p.grad[0] = 0.5f;
  p.grad[1] = -2.0f;
  Adam adam;
  adam.Step(p.list());
  // m / (1 - b1) = g and v / (1 - b2) = g^2 to float precision: the step is lr * g / (|g| + eps).
  EXPECT_NEAR(p.value[0], -1e-3 * 0.5 / (0.5 + 1e-8), 4e-7 * 1e-3);
  EXPECT_NEAR(p.value[1], 1e-3 * 2.0 / (2.0 + 1e-8), 4e-7 * 1e-3);

  // beta1 = 0.99: 1.0f - 0.99f = 0.0099999905f is 9.5e-7 away from 0.01f; beta2 = 0.5 is exact.
  OneParameter q;
  q.value[0] = 0.0f;
  q.grad[0] = 1.0f;
  Adam adam99({.lr = 1e-3, .beta1 = 0.99, .beta2 = 0.5, .eps = 1e-8});
  adam99.Step(q.list());
  EXPECT_NEAR(q.value[0], -1e-3 / (1.0 + 1e-8), 4e-7 * 1e-3);
}

TEST(SgdTest, PlainAndMomentumSteps) {
  OneParameter p;
  p.value[0] = 1.0f;
  p.grad[0] = 2.0f;
  Sgd sgd({.lr = 0.1, .momentum = 0.0});
  sgd.Step(p.list());
  EXPECT_FLOAT_EQ(p.value[0], 1.0f - 0.2f);

  OneParameter q;
  q.value[0] = 1.0f;
  q.grad[0] = 2.0f;
  Sgd momentum({.lr = 0.1, .momentum = 0.9});
  momentum.Step(q.list());  // buffer = g = 2
  q.grad[0] = 1.0f;
  momentum.Step(q.list());  // buffer = 0.9 * 2 + 1 = 2.8
  EXPECT_NEAR(q.value[0], 1.0 - 0.1 * 2.0 - 0.1 * 2.8, 1e-6);
}

}  // namespace
}  // namespace nanotune::train
