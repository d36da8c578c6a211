#include "core/geometry/state_consistency.h"

#include <cmath>
#include <memory>
#include <numbers>
#include <vector>

#include <Eigen/Geometry>
#include <ceres/gradient_checker.h>
#include <ceres/manifold.h>
#include <gtest/gtest.h>

namespace nanotune::geometry {
namespace {

constexpr double kPi = std::numbers::pi;

// SE(3) built independently of Pose4: Trans(x, y, z) * Rz(phi) with Eigen's geometry module.
Eigen::Matrix4d Se3(double x, double y, double z, double phi) {
  Eigen::Affine3d t = Eigen::Translation3d(x, y, z) * Eigen::AngleAxisd(phi, Eigen::Vector3d::UnitZ());
  return t.matrix();
}
Eigen::Matrix4d Se3(const Pose4d& p) { return Se3(p.x, p.y, p.z, p.phi); }

// The 4-DOF difference of two SE(3) matrices: translation difference, yaw difference wrapped.
Eigen::Vector4d MatrixDifference(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  const double yaw_a = std::atan2(a(1, 0), a(0, 0));
  const double yaw_b = std::atan2(b(1, 0), b(0, 0));
  double d = yaw_a - yaw_b;
  while (d > kPi) d -= 2 * kPi;
  while (d <= -kPi) d += 2 * kPi;
  return {a(0, 3) - b(0, 3), a(1, 3) - b(1, 3), a(2, 3) - b(2, 3), d};
}

struct PairCase {
  Pose4d prediction_i, prediction_j, odometry_ij, subject_motion_ij;
};

std::vector<PairCase> HandBuiltCases() {
  return {
      {{1.5, 0.2, -0.1, 0.3}, {1.2, -0.4, 0.0, -0.5}, {0.3, 0.1, 0.05, 0.2}, Pose4d::Identity()},
      {{2.0, -1.0, 0.5, 2.9}, {0.8, 1.1, -0.3, -2.8}, {-0.5, 0.7, -0.2, 1.4}, {0.1, -0.2, 0.0, 0.4}},
      {{0.5, 0.0, 0.0, -3.0}, {3.0, 2.0, 1.0, 3.0}, {1.0, -1.0, 0.0, -2.5}, {0.3, 0.3, 0.1, -3.1}},
  };
}

TEST(StateConsistencyTest, ResidualMatchesPlainMatrixArithmetic) {
  for (const PairCase& c : HandBuiltCases()) {
    const Eigen::Matrix4d composed =
        Se3(c.prediction_i).inverse() * Se3(c.odometry_ij) * Se3(c.prediction_j);
    const Eigen::Vector4d expected = MatrixDifference(composed, Se3(c.subject_motion_ij));
    const PairConsistency e = EvaluateStateConsistency(c.prediction_i, c.prediction_j,
                                                       c.odometry_ij, c.subject_motion_ij);
    EXPECT_LT((e.residual - expected).norm(), 1e-12)
        << e.residual.transpose() << " vs " << expected.transpose();
    EXPECT_NEAR(e.l1, expected.cwiseAbs().sum(), 1e-12);
  }
}

TEST(StateConsistencyTest, PerfectPairFromWorldPosesGivesZeroResidual) {
  // Drone and subject poses in the world; labels and motions derived by matrices.
  const Eigen::Matrix4d d_i = Se3(0.0, 0.0, 1.4, 0.2), d_j = Se3(0.6, -0.3, 1.5, -0.4);
  const Eigen::Matrix4d h_i = Se3(1.5, 0.5, 1.7, 2.8), h_j = Se3(1.9, 0.1, 1.7, -3.0);
  const Pose4d pred_i = Pose4d::FromMatrix(d_i.inverse() * h_i);
  const Pose4d pred_j = Pose4d::FromMatrix(d_j.inverse() * h_j);
  const Pose4d odometry = Pose4d::FromMatrix(d_i.inverse() * d_j);
  const Pose4d subject = Pose4d::FromMatrix(h_i.inverse() * h_j);
  const PairConsistency e = EvaluateStateConsistency(pred_i, pred_j, odometry, subject);
  EXPECT_LT(e.residual.norm(), 1e-12);
  EXPECT_LT(e.l1, 1e-12);
}

TEST(StateConsistencyTest, IdentityEverywhereGivesZeroResidual) {
  const Pose4d p{1.3, -0.2, 0.4, 1.0};
  const PairConsistency e = EvaluateStateConsistency(p, p, Pose4d::Identity());
  EXPECT_LT(e.residual.norm(), 1e-14);
}

TEST(StateConsistencyTest, AngleIsWrappedAtPlusMinusPi) {
  // Both predictions at the same place, angles 3.1 and -3.1: the composed yaw is
  // -6.2 rad = 2 pi - 6.2 = 0.0832 rad, not -6.2.
  const PairConsistency e = EvaluateStateConsistency({1.0, 0.0, 0.0, 3.1}, {1.0, 0.0, 0.0, -3.1},
                                                     Pose4d::Identity());
  EXPECT_NEAR(e.residual[3], 2 * kPi - 6.2, 1e-12);
  // Target just below +pi, composed just above -pi: the difference is 2 * 0.01 rad.
  const PairConsistency f = EvaluateStateConsistency(
      Pose4d::Identity(), {0.0, 0.0, 0.0, -kPi + 0.01}, Pose4d::Identity(), {0.0, 0.0, 0.0, kPi - 0.01});
  EXPECT_NEAR(f.residual[3], 0.02, 1e-12);
}

TEST(StateConsistencyTest, GradientCheckerAcceptsAutodiffJacobians) {
  for (const PairCase& c : HandBuiltCases()) {
    const std::unique_ptr<ceres::CostFunction> cost(
        StateConsistencyResidual::Create(c.odometry_ij, c.subject_motion_ij));
    // A typed vector of null manifolds: the nullptr overload is ambiguous in Ceres 2.1.
    const std::vector<const ceres::Manifold*> manifolds(2, nullptr);
    ceres::NumericDiffOptions options;
    ceres::GradientChecker checker(cost.get(), &manifolds, options);
    const Eigen::Vector4d p_i = c.prediction_i.Vector(), p_j = c.prediction_j.Vector();
    const double* parameters[2] = {p_i.data(), p_j.data()};
    // No ProbeResults: Debian's libceres is built for baseline x86-64, and a
    // ProbeResults filled there and destroyed in code built with AVX (-march=native)
    // crashes (reproduced with a 10-line program; fine without -march=native). The
    // boolean verdict is all this test needs.
    EXPECT_TRUE(checker.Probe(parameters, 1e-7, nullptr));
  }
}

TEST(StateConsistencyTest, L1GradientMatchesFiniteDifferences) {
  const PairCase c = HandBuiltCases()[1];
  const PairConsistency e = EvaluateStateConsistency(c.prediction_i, c.prediction_j,
                                                     c.odometry_ij, c.subject_motion_ij);
  const double h = 1e-6;
  for (int k = 0; k < 4; ++k) {
    Eigen::Vector4d plus = c.prediction_i.Vector(), minus = plus;
    plus[k] += h;
    minus[k] -= h;
    const double numeric = (EvaluateStateConsistency(Pose4d::FromVector(plus), c.prediction_j,
                                                     c.odometry_ij, c.subject_motion_ij).l1 -
                            EvaluateStateConsistency(Pose4d::FromVector(minus), c.prediction_j,
                                                     c.odometry_ij, c.subject_motion_ij).l1) /
                           (2 * h);
    EXPECT_NEAR(e.gradient_i[k], numeric, 1e-6) << "component " << k;
  }
}

TEST(StateConsistencyTest, BatchLossAveragesPairsAndAccumulatesGradients) {
  const std::vector<PairCase> cases = HandBuiltCases();
  // Frames 0,1 form pair A; frames 1,2 form pair B (frame 1 shared).
  const std::vector<Pose4d> poses = {cases[0].prediction_i, cases[0].prediction_j,
                                     cases[1].prediction_j};
  const PoseRows rows = ToRows(poses);
  const std::vector<PosePair> pairs = {{0, 1, cases[0].odometry_ij, cases[0].subject_motion_ij},
                                       {1, 2, cases[1].odometry_ij, cases[1].subject_motion_ij}};
  const LossAndGradient loss = StateConsistencyLoss(rows, pairs, L1Reduction::kSumOverOutputs);
  const PairConsistency a = EvaluateStateConsistency(poses[0], poses[1], pairs[0].odometry_ij,
                                                     pairs[0].subject_motion_ij);
  const PairConsistency b = EvaluateStateConsistency(poses[1], poses[2], pairs[1].odometry_ij,
                                                     pairs[1].subject_motion_ij);
  EXPECT_NEAR(loss.value, (a.l1 + b.l1) / 2, 1e-12);
  // The default reduction also averages over the four outputs, like nn.L1Loss.
  const LossAndGradient mean = StateConsistencyLoss(rows, pairs);
  EXPECT_NEAR(mean.value, (a.l1 + b.l1) / 8, 1e-12);
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(mean.gradient(r, k), loss.gradient(r, k) / 4, 1e-15);
  }
  ASSERT_EQ(loss.gradient.rows(), 3);
  // Central differences of the whole batch loss.
  const double h = 1e-6;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 4; ++k) {
      PoseRows plus = rows, minus = rows;
      plus(r, k) += h;
      minus(r, k) -= h;
      const double numeric = (StateConsistencyLoss(plus, pairs, L1Reduction::kSumOverOutputs).value -
                              StateConsistencyLoss(minus, pairs, L1Reduction::kSumOverOutputs).value) /
                             (2 * h);
      EXPECT_NEAR(loss.gradient(r, k), numeric, 1e-6) << "row " << r << " col " << k;
    }
  }
}

TEST(StateConsistencyTest, TaskLossByHand) {
  PoseRows rows(2, 4);
  rows << 1.0, 0.5, 0.0, 3.0,  //
      2.0, -1.0, 0.2, 0.0;
  // Frame 0 against (1.5, 0.0, 0.1, -3.0): |-.5| + |.5| + |-.1| + wrap(6.0)=|6 - 2pi|.
  // Frame 1 against itself: 0.
  const std::vector<TaskTarget> targets = {{0, {1.5, 0.0, 0.1, -3.0}}, {1, {2.0, -1.0, 0.2, 0.0}}};
  const LossAndGradient loss = TaskLoss(rows, targets, L1Reduction::kSumOverOutputs);
  EXPECT_NEAR(loss.value, (0.5 + 0.5 + 0.1 + (2 * kPi - 6.0)) / 2, 1e-12);
  // Signs: x below target, y above, z below, phi: 3.0 - (-3.0) wraps to 6 - 2 pi < 0.
  EXPECT_DOUBLE_EQ(loss.gradient(0, 0), -0.5);
  EXPECT_DOUBLE_EQ(loss.gradient(0, 1), 0.5);
  EXPECT_DOUBLE_EQ(loss.gradient(0, 2), -0.5);
  EXPECT_DOUBLE_EQ(loss.gradient(0, 3), -0.5);
  EXPECT_EQ(loss.gradient.row(1).norm(), 0.0);
  // Mean over frames and outputs (nn.L1Loss): 8 absolute differences.
  const LossAndGradient mean = TaskLoss(rows, targets);
  EXPECT_NEAR(mean.value, (0.5 + 0.5 + 0.1 + (2 * kPi - 6.0)) / 8, 1e-12);
  EXPECT_DOUBLE_EQ(mean.gradient(0, 1), 0.125);
  EXPECT_EQ(TaskLoss(rows, {}).value, 0.0);
}

TEST(StateConsistencyTest, TotalLossWeightsStateConsistency) {
  PoseRows rows(1, 4);
  rows << 1.0, 0.0, 0.0, 0.0;
  const LossAndGradient task = TaskLoss(rows, std::vector<TaskTarget>{{0, {0.0, 0.0, 0.0, 0.0}}},
                                        L1Reduction::kSumOverOutputs);
  LossAndGradient sc{2.0, PoseRows::Constant(1, 4, 1.0)};
  const LossAndGradient total = TotalLoss(task, sc, 0.5);
  EXPECT_DOUBLE_EQ(total.value, 1.0 + 0.5 * 2.0);
  EXPECT_DOUBLE_EQ(total.gradient(0, 0), 1.0 + 0.5);
  EXPECT_DOUBLE_EQ(total.gradient(0, 1), 0.5);
  EXPECT_THROW(TotalLoss(task, LossAndGradient{0.0, PoseRows::Zero(3, 4)}), std::invalid_argument);
}

TEST(StateConsistencyTest, PropagatedTargetIsTheStillSubjectSeenFromTheNewDronePose) {
  const Eigen::Matrix4d d_i = Se3(0.0, 0.0, 1.4, 0.3), d_j = Se3(-0.7, 0.4, 1.2, 1.1);
  const Eigen::Matrix4d h = Se3(1.5, -0.2, 1.7, -2.5);
  const Pose4d label_i = Pose4d::FromMatrix(d_i.inverse() * h);
  const Pose4d odometry = Pose4d::FromMatrix(d_i.inverse() * d_j);
  const Pose4d target_j = PropagateStillTarget(label_i, odometry);
  const Eigen::Vector4d expected = MatrixDifference(d_j.inverse() * h, Eigen::Matrix4d::Identity());
  EXPECT_LT((target_j.Vector() - expected).norm(), 1e-12);
}

TEST(StateConsistencyTest, TrajectoryConsistencyOfPerfectAndBiasedPredictions) {
  // A still subject seen from a drone moving along a line; perfect predictions agree
  // with the odometry; a constant offset in x on every prediction does not cancel when
  // the drone rotates between frames.
  const Eigen::Matrix4d h = Se3(3.0, 0.0, 1.7, kPi);
  std::vector<Pose4d> drone, predictions, biased;
  for (int k = 0; k < 6; ++k) {
    const Eigen::Matrix4d d = Se3(0.2 * k, 0.1 * k, 1.4, 0.15 * k);
    drone.push_back(Pose4d::FromMatrix(d));
    predictions.push_back(Pose4d::FromMatrix(d.inverse() * h));
    Pose4d b = predictions.back();
    b.x += 0.3;
    biased.push_back(b);
  }
  const std::vector<PosePair> pairs = LagPairs(drone, 2);
  ASSERT_EQ(pairs.size(), 4u);
  EXPECT_EQ(pairs[1].i, 1);
  EXPECT_EQ(pairs[1].j, 3);
  const ConsistencyStats perfect = CheckTrajectoryConsistency(ToRows(predictions), pairs);
  EXPECT_EQ(perfect.pairs, 4);
  EXPECT_LT(perfect.max_abs.maxCoeff(), 1e-12);
  const ConsistencyStats off = CheckTrajectoryConsistency(ToRows(biased), pairs);
  EXPECT_GT(off.mean_l1, 0.01);
  EXPECT_NEAR(off.mean_l1, off.mean_abs.sum(), 1e-15);
  EXPECT_THROW(LagPairs(drone, 0), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::geometry
