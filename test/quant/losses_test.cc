// The fixed-point losses: CORDIC sine and cosine against libm, and the
// state-consistency residual and Jacobians against Ceres's automatic derivatives of
// the float residual (core/geometry/state_consistency.h) at random poses.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/geometry/state_consistency.h"
#include "core/train/finetune.h"
#include "quant/int/losses.h"
#include "quant/int/trig.h"

namespace nanotune::quant {
namespace {

constexpr double kOneQ16 = 65536.0, kOneQ30 = 1073741824.0;

int32_t ToQ16(double v) { return static_cast<int32_t>(std::lround(v * kOneQ16)); }
PoseQ16 ToQ16(const geometry::Pose4d& p) { return {ToQ16(p.x), ToQ16(p.y), ToQ16(p.z), ToQ16(p.phi)}; }
// The pose the integer path actually sees (Q16-rounded), for a like-for-like reference.
geometry::Pose4d FromQ16(const PoseQ16& q) { return {q[0] / kOneQ16, q[1] / kOneQ16, q[2] / kOneQ16, q[3] / kOneQ16}; }

TEST(QuantTrig, CordicMatchesLibm) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> angle(-20.0, 20.0);
  double worst = 0;
  for (int k = 0; k < 20000; ++k) {
    const int32_t a = ToQ16(angle(rng));
    const SinCos sc = SinCosQ16(a);
    const double exact = a / kOneQ16;
    worst = std::max({worst, std::abs(sc.sin / kOneQ30 - std::sin(exact)), std::abs(sc.cos / kOneQ30 - std::cos(exact))});
  }
  EXPECT_LT(worst, 3e-8);  // 2^-25: 31 CORDIC steps truncate each shift (measured 1.25e-8)
}

TEST(QuantTrig, WrapAngleIntoHalfOpenInterval) {
  EXPECT_EQ(WrapAngleQ16(kPiQ16), kPiQ16);    // pi stays
  EXPECT_EQ(WrapAngleQ16(-kPiQ16), kPiQ16);   // -pi -> pi
  EXPECT_EQ(WrapAngleQ16(kPiQ16 + 1), -kPiQ16 + 1);
  EXPECT_EQ(WrapAngleQ16(int64_t{7} * kPiQ16 + 5), -kPiQ16 + 5);
  EXPECT_EQ(WrapAngleQ16(-3), -3);
}

TEST(QuantLosses, StateConsistencyMatchesCeresAutodiff) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> position(-3.0, 3.0), angle(-3.1, 3.1), small(-0.5, 0.5);
  double worst_residual = 0, worst_jacobian = 0;
  for (int k = 0; k < 500; ++k) {
    const PoseQ16 pi = ToQ16(geometry::Pose4d{position(rng), position(rng), small(rng), angle(rng)});
    const PoseQ16 pj = ToQ16(geometry::Pose4d{position(rng), position(rng), small(rng), angle(rng)});
    const PoseQ16 odo = ToQ16(geometry::Pose4d{small(rng), small(rng), small(rng), angle(rng)});
    const PoseQ16 subject = ToQ16(geometry::Pose4d{small(rng), small(rng), small(rng), small(rng)});
    const geometry::PairConsistency ref =
        geometry::EvaluateStateConsistency(FromQ16(pi), FromQ16(pj), FromQ16(odo), FromQ16(subject));
    const PairResidualQ q = StateConsistencyResidualQ(pi, pj, odo, subject);
    for (int r = 0; r < 4; ++r) {
      // Skip a wrapped angle residual right at +-pi, where the two sides may wrap apart.
      if (r == 3 && std::abs(std::abs(ref.residual[3]) - M_PI) < 1e-3) continue;
      worst_residual = std::max(worst_residual, std::abs(q.residual[r] / kOneQ16 - ref.residual[r]));
      for (int c = 0; c < 4; ++c) {
        worst_jacobian = std::max(worst_jacobian, std::abs(q.jacobian_i[r * 4 + c] / kOneQ30 - ref.jacobian_i(r, c)));
        worst_jacobian = std::max(worst_jacobian, std::abs(q.jacobian_j[r * 4 + c] / kOneQ30 - ref.jacobian_j(r, c)));
      }
    }
  }
  // Q16 rounding of two rotations (3 x 2^-17 each) and CORDIC error x 10 m.
  EXPECT_LT(worst_residual, 6e-5);  // measured 1.6e-5
  // The phi column carries the rounded residual (6e-5); the rest is CORDIC only.
  EXPECT_LT(worst_jacobian, 5e-5);  // measured 1.6e-5
  RecordProperty("worst_residual", std::to_string(worst_residual));
  RecordProperty("worst_jacobian", std::to_string(worst_jacobian));
}

TEST(QuantLosses, TaskLossHandComputed) {
  // One target; prediction - target = (+0.5, -0.25, 0, angle wrap): phi 3.0 vs -3.0 is
  // 6.0 - 2 pi = -0.283 after wrapping, so its sign is negative.
  const std::vector<int32_t> predictions = {ToQ16(1.5), ToQ16(-0.25), ToQ16(2.0), ToQ16(3.0)};
  const std::vector<TaskTargetQ> targets = {{0, {ToQ16(1.0), 0, ToQ16(2.0), ToQ16(-3.0)}}};
  std::vector<int64_t> grad(4, 0);
  LossAccumulator loss;
  const int64_t weight = int64_t{1} << 28;  // 1/4
  AddTaskLoss(predictions, targets, weight, grad, &loss);
  const double wrapped = 6.0 - 2 * M_PI;
  EXPECT_NEAR(loss.task_l1_sum_q16 / kOneQ16, 0.5 + 0.25 + 0 + std::abs(wrapped), 1e-4);
  const double unit = std::ldexp(1.0, kLossGradientExponent);
  EXPECT_DOUBLE_EQ(grad[0] * unit, 0.25);
  EXPECT_DOUBLE_EQ(grad[1] * unit, -0.25);
  EXPECT_EQ(grad[2], 0);
  EXPECT_DOUBLE_EQ(grad[3] * unit, -0.25);
}

TEST(QuantLosses, StateConsistencyGradientIsJacobianTransposeSign) {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  for (int k = 0; k < 50; ++k) {
    const geometry::Pose4d a{u(rng), u(rng), u(rng), u(rng)}, b{u(rng), u(rng), u(rng), u(rng)};
    const geometry::Pose4d odo{0.3 * u(rng), 0.3 * u(rng), 0.1 * u(rng), u(rng)};
    const std::vector<int32_t> predictions = {ToQ16(a.x), ToQ16(a.y), ToQ16(a.z), ToQ16(a.phi),
                                              ToQ16(b.x), ToQ16(b.y), ToQ16(b.z), ToQ16(b.phi)};
    const PoseQ16 zero{0, 0, 0, 0};
    const std::vector<PairQ> pairs = {{0, 1, ToQ16(odo), zero}};
    std::vector<int64_t> grad(8, 0);
    LossAccumulator loss;
    AddStateConsistencyLoss(predictions, pairs, int64_t{1} << 30, grad, &loss);
    const geometry::PairConsistency ref = geometry::EvaluateStateConsistency(
        FromQ16({predictions[0], predictions[1], predictions[2], predictions[3]}),
        FromQ16({predictions[4], predictions[5], predictions[6], predictions[7]}), FromQ16(ToQ16(odo)));
    const double unit = std::ldexp(1.0, kLossGradientExponent);
    for (int c = 0; c < 4; ++c) {
      EXPECT_NEAR(grad[c] * unit, ref.gradient_i[c], 2e-4);
      EXPECT_NEAR(grad[4 + c] * unit, ref.gradient_j[c], 2e-4);
    }
    EXPECT_NEAR(loss.sc_l1_sum_q16 / kOneQ16, ref.l1, 2e-4);
  }
}

// The integer carried target against the float path's rule (train::CarriedErrorTargets)
// on the same Q16 poses: x, y, z are sums of Q16 values, exact in both; phi wraps at
// kPiQ16 in one and at pi in the other, which differ by under half a unit, so the two
// agree on the circle to within a unit a wrap.
TEST(QuantLosses, CarriedTargetIsTheFloatRuleInQ16) {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> position(-3.0, 3.0), angle(-M_PI, M_PI);
  const auto pose = [&] { return ToQ16(geometry::Pose4d{position(rng), position(rng), position(rng), angle(rng)}); };
  for (int k = 0; k < 2000; ++k) {
    const PoseQ16 start = pose(), source = pose(), target = pose();
    const PoseQ16 carried = CarriedTargetQ(start, source, target);
    const std::vector<int> frames = {0, 1};
    const std::vector<geometry::Pose4d> starts = {FromQ16(start), FromQ16(source)};
    const std::vector<geometry::TaskTarget> targets = {{1, FromQ16(target)}};
    const std::vector<data::NearestTarget> nearest = {{0, 1, 0}};
    const geometry::Pose4d expected = train::CarriedErrorTargets(frames, starts, targets, nearest)[0].target;
    EXPECT_EQ(carried[0], ToQ16(expected.x)) << k;
    EXPECT_EQ(carried[1], ToQ16(expected.y)) << k;
    EXPECT_EQ(carried[2], ToQ16(expected.z)) << k;
    EXPECT_LE(std::abs(geometry::WrapAngle(carried[3] / kOneQ16 - expected.phi)), 2.0 / kOneQ16) << k;
    EXPECT_LE(std::abs(carried[3]), kPiQ16) << k;
  }
}

}  // namespace
}  // namespace nanotune::quant
