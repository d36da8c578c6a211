#include "core/report/statistics.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

namespace nanotune::report {
namespace {

// Quantiles from a printed t table (e.g. NIST/SEMATECH e-Handbook, Table 1.4.3.2).
TEST(StudentTTest, QuantilesMatchTheTable) {
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.706205, 1e-5);
  EXPECT_NEAR(StudentTQuantile(0.975, 2), 4.302653, 1e-6);
  EXPECT_NEAR(StudentTQuantile(0.975, 8), 2.306004, 1e-6);
  EXPECT_NEAR(StudentTQuantile(0.975, 30), 2.042272, 1e-6);
  EXPECT_NEAR(StudentTQuantile(0.95, 5), 2.015048, 1e-6);
  EXPECT_NEAR(StudentTQuantile(0.975, 1e6), 1.959966, 1e-5);  // the normal limit
  EXPECT_NEAR(StudentTQuantile(0.025, 2), -4.302653, 1e-6);   // symmetric
}

TEST(StudentTTest, CdfOfOneDegreeIsTheCauchyCdf) {
  for (double t : {-3.0, -0.5, 0.0, 0.7, 4.0}) {
    EXPECT_NEAR(StudentTCdf(t, 1), 0.5 + std::atan(t) / M_PI, 1e-12) << t;
  }
}

TEST(MeanConfidenceIntervalTest, ThreeValues) {
  // 1, 2, 3: mean 2, sample sd 1, half width t(0.975, 2) / sqrt(3).
  const std::vector<double> values = {1.0, 2.0, 3.0};
  const MeanInterval ci = MeanConfidenceInterval(values);
  EXPECT_EQ(ci.n, 3);
  EXPECT_DOUBLE_EQ(ci.mean, 2.0);
  EXPECT_NEAR(ci.stddev, 1.0, 1e-12);
  EXPECT_NEAR(ci.half_width, 4.302653 / std::sqrt(3.0), 1e-6);
  EXPECT_NEAR(ci.lower(), 2.0 - 2.484138, 1e-6);
  EXPECT_NEAR(ci.upper(), 2.0 + 2.484138, 1e-6);
}

TEST(MeanConfidenceIntervalTest, NineValues) {
  // 1..9: mean 5, sum of squares 60, sd sqrt(60 / 8), half width t(0.975, 8) sd / 3.
  const std::vector<double> values = {3, 1, 4, 9, 2, 6, 5, 8, 7};
  const MeanInterval ci = MeanConfidenceInterval(values);
  EXPECT_EQ(ci.n, 9);
  EXPECT_NEAR(ci.mean, 5.0, 1e-12);
  EXPECT_NEAR(ci.stddev, std::sqrt(7.5), 1e-12);
  EXPECT_NEAR(ci.half_width, 2.306004 * std::sqrt(7.5) / 3.0, 1e-6);
}

TEST(MeanConfidenceIntervalTest, OneValueHasNoWidthAndEmptyThrows) {
  const std::vector<double> one = {0.4};
  const MeanInterval ci = MeanConfidenceInterval(one);
  EXPECT_DOUBLE_EQ(ci.mean, 0.4);
  EXPECT_DOUBLE_EQ(ci.half_width, 0.0);
  EXPECT_THROW(MeanConfidenceInterval(std::vector<double>{}), std::invalid_argument);
  EXPECT_THROW(MeanConfidenceInterval(one, 1.0), std::invalid_argument);
  EXPECT_THROW(StudentTQuantile(0.975, 0), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::report
