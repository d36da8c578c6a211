#include "core/data/metrics.h"

#include <cmath>
#include <numbers>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace nanotune::data {
namespace {

using geometry::Pose4d;
constexpr double kPi = std::numbers::pi;

std::vector<Pose4d> Labels() {
  // phi values straddle +-pi, where a naive arithmetic mean (0) would be far off.
  return {{1.0, -1.0, 0.2, 3.0}, {2.0, 0.5, -0.3, -3.0}, {1.5, 1.5, 0.4, 2.8}, {2.5, -0.5, 0.1, -2.9}};
}

TEST(MetricsTest, PerfectPredictorHasZeroErrorAndUnitR2) {
  const RegressionMetrics m = ComputeRegressionMetrics(Labels(), Labels());
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(m.mae[k], 0.0);
    EXPECT_DOUBLE_EQ(m.r2[k], 1.0);
  }
  EXPECT_DOUBLE_EQ(m.mean_r2, 1.0);
  EXPECT_EQ(m.frames, 4);
}

TEST(MetricsTest, MeanPredictorHasZeroR2) {
  const std::vector<Pose4d> labels = Labels();
  // Means by hand: x 7/4, y 0.5/4, z 0.4/4; phi circular mean of (3.0, -3.0, 2.8, -2.9).
  const double phi_mean = std::atan2(std::sin(3.0) + std::sin(-3.0) + std::sin(2.8) + std::sin(-2.9),
                                     std::cos(3.0) + std::cos(-3.0) + std::cos(2.8) + std::cos(-2.9));
  EXPECT_GT(std::abs(phi_mean), 3.0);  // near pi, not near the arithmetic mean -0.025
  const std::vector<Pose4d> constant(4, Pose4d{1.75, 0.125, 0.1, phi_mean});
  const RegressionMetrics m = ComputeRegressionMetrics(constant, labels);
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(m.r2[k], 0.0, 1e-12) << kOutputNames[k];
  EXPECT_NEAR(m.mean_r2, 0.0, 1e-12);
}

TEST(MetricsTest, MaeByHandWithWrappedAngle) {
  const std::vector<Pose4d> labels = {{1.0, 0.0, 0.0, 3.1}, {2.0, 1.0, -1.0, 0.0}};
  const std::vector<Pose4d> predictions = {{1.5, -0.5, 0.0, -3.1}, {1.0, 1.0, -0.5, 0.2}};
  const RegressionMetrics m = ComputeRegressionMetrics(predictions, labels);
  EXPECT_NEAR(m.mae[0], (0.5 + 1.0) / 2, 1e-12);
  EXPECT_NEAR(m.mae[1], (0.5 + 0.0) / 2, 1e-12);
  EXPECT_NEAR(m.mae[2], (0.0 + 0.5) / 2, 1e-12);
  // -3.1 vs 3.1 is 2 pi - 6.2 = 0.0832 rad apart on the circle.
  EXPECT_NEAR(m.mae[3], ((2 * kPi - 6.2) + 0.2) / 2, 1e-12);
  EXPECT_NEAR(m.mean_mae, (0.75 + 0.25 + 0.25 + m.mae[3]) / 4, 1e-12);
  // R^2 of x by hand: SS_res = 0.25 + 1 = 1.25, SS_tot = 0.25 + 0.25 = 0.5 -> -1.5.
  EXPECT_NEAR(m.r2[0], -1.5, 1e-12);
}

TEST(MetricsTest, RejectsMismatchedOrConstantLabels) {
  EXPECT_THROW(ComputeRegressionMetrics(Labels(), std::vector<Pose4d>(3)), std::invalid_argument);
  const std::vector<Pose4d> constant(3, Pose4d{1, 2, 3, 0});
  EXPECT_THAT([&] { ComputeRegressionMetrics(constant, constant); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("constant")));
}

TEST(MetricsTest, SubjectMatrixAveragesFoldsAndPrintsPercent) {
  SubjectR2Matrix matrix;
  matrix.Add("A", "A", 0.5);
  matrix.Add("A", "A", 0.7);
  matrix.Add("A", "B", -0.2);
  matrix.Add("B", "A", 0.1);
  EXPECT_NEAR(matrix.Mean("A", "A"), 0.6, 1e-12);
  EXPECT_EQ(matrix.Runs("A", "A"), 2);
  EXPECT_TRUE(std::isnan(matrix.Mean("B", "B")));
  EXPECT_EQ(matrix.FinetuneSubjects(), (std::vector<std::string>{"A", "B"}));
  const std::string md = matrix.ToMarkdown();
  EXPECT_THAT(md, ::testing::HasSubstr("| A | 60.0 | -20.0 |"));
  EXPECT_THAT(md, ::testing::HasSubstr("| B | 10.0 | - |"));
}

TEST(DegenerationGuardTest, FiresOnAConstantPredictor) {
  const std::vector<Pose4d> constant(4, Pose4d{1.7, 0.1, 0.1, 3.1});
  const DegenerationVerdict v = CheckDegeneration(constant, Labels());
  EXPECT_TRUE(v.degenerate);
  EXPECT_NEAR(v.mean_spread_ratio, 0.0, 1e-12);
  EXPECT_THAT(v.message, ::testing::HasSubstr("DEGENERATE"));
}

TEST(DegenerationGuardTest, FiresOnANearlyConstantPredictor) {
  // Predictions shrunk to 10% of the labels' deviations around their means.
  std::vector<Pose4d> shrunk;
  for (const Pose4d& l : Labels()) {
    shrunk.push_back({1.75 + 0.1 * (l.x - 1.75), 0.125 + 0.1 * (l.y - 0.125), 0.1 + 0.1 * (l.z - 0.1),
                      kPi + 0.1 * geometry::WrapAngle(l.phi - kPi)});
  }
  const DegenerationVerdict v = CheckDegeneration(shrunk, Labels());
  EXPECT_TRUE(v.degenerate);
  EXPECT_NEAR(v.spread_ratio[0], 0.1, 1e-12);
}

TEST(DegenerationGuardTest, DoesNotFireOnAGoodPredictor) {
  std::vector<Pose4d> good = Labels();
  const double noise[4] = {0.1, -0.1, 0.05, -0.05};
  for (int k = 0; k < 4; ++k) {
    good[k].x += noise[k];
    good[k].phi += noise[(k + 1) % 4];
  }
  const DegenerationVerdict v = CheckDegeneration(good, Labels());
  EXPECT_FALSE(v.degenerate) << v.message;
  EXPECT_GT(v.mean_spread_ratio, 0.8);
  EXPECT_DOUBLE_EQ(CheckDegeneration(Labels(), Labels()).mean_spread_ratio, 1.0);
  for (bool c : v.collapsed) EXPECT_FALSE(c);
}

TEST(DegenerationGuardTest, ReportsASingleCollapsedOutput) {
  // Perfect x, y, z; phi constant: mean ratio 0.75, not degenerate, but phi collapsed.
  std::vector<Pose4d> predictions = Labels();
  for (Pose4d& p : predictions) p.phi = 3.0;
  const DegenerationVerdict v = CheckDegeneration(predictions, Labels());
  EXPECT_FALSE(v.degenerate);
  EXPECT_NEAR(v.mean_spread_ratio, 0.75, 1e-12);
  EXPECT_TRUE(v.collapsed[3]);
  EXPECT_FALSE(v.collapsed[0]);
  EXPECT_THAT(v.message, ::testing::HasSubstr("output phi collapsed"));
}

}  // namespace
}  // namespace nanotune::data
