#include "core/data/paired_bootstrap.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace nanotune::data {
namespace {

Eigen::MatrixXd Column(const std::vector<double>& values) {
  Eigen::MatrixXd m(values.size(), 1);
  for (size_t k = 0; k < values.size(); ++k) m(k, 0) = values[k];
  return m;
}

std::vector<double> Normal(int n, double mean, uint64_t seed) {
  std::mt19937_64 engine(seed);
  std::normal_distribution<double> normal(mean, 1.0);
  std::vector<double> v(n);
  for (double& x : v) x = normal(engine);
  return v;
}

TEST(PairedBootstrapTest, AConstantDifferenceHasNoSpread) {
  const auto bounds = PairedBlockBootstrap(Column(std::vector<double>(40, 0.25)), {.block = 4});
  ASSERT_EQ(bounds.size(), 1u);
  EXPECT_DOUBLE_EQ(bounds[0].mean, 0.25);
  EXPECT_NEAR(bounds[0].lower, 0.25, 1e-12);
  EXPECT_NEAR(bounds[0].upper, 0.25, 1e-12);
}

TEST(PairedBootstrapTest, TheBoundsOfIndependentNoiseCoverTheTrueMeanAtTheirLevel) {
  // One-sided 90% lower bounds of a zero-mean sample exceed 0 in about 10% of samples
  // (a little more for n = 64, where the bootstrap is slightly narrow).
  int above = 0;
  const int trials = 300;
  for (int t = 0; t < trials; ++t) {
    const auto b = PairedBlockBootstrap(Column(Normal(64, 0.0, 1000 + t)), {.resamples = 500, .seed = 7});
    if (b[0].lower > 0) ++above;
    EXPECT_LT(b[0].lower, b[0].upper);
  }
  EXPECT_GT(above, trials * 0.04);
  EXPECT_LT(above, trials * 0.18);
}

TEST(PairedBootstrapTest, AClearShiftIsFound) {
  const auto b = PairedBlockBootstrap(Column(Normal(64, 1.0, 3)), {});
  EXPECT_GT(b[0].lower, 0.5);  // the standard error is 1/8
  EXPECT_LT(b[0].upper, 1.5);
}

TEST(PairedBootstrapTest, BlocksWidenTheBoundsOfCorrelatedItems) {
  // 12 independent values, each repeated 10 times: 120 items, but the mean's standard
  // error is that of 12 values, sqrt(10) times the one of 120 independent items.
  const std::vector<double> distinct = Normal(12, 0.0, 11);
  std::vector<double> repeated;
  for (double v : distinct) repeated.insert(repeated.end(), 10, v);
  const auto single = PairedBlockBootstrap(Column(repeated), {.block = 1});
  const auto blocks = PairedBlockBootstrap(Column(repeated), {.block = 10});
  const double single_width = single[0].upper - single[0].lower;
  const double block_width = blocks[0].upper - blocks[0].lower;
  EXPECT_GT(block_width, 2.0 * single_width);
}

TEST(PairedBootstrapTest, ColumnsStayPairedAndTheSeedFixesTheBits) {
  Eigen::MatrixXd m(50, 2);
  const std::vector<double> v = Normal(50, 0.3, 5);
  for (int k = 0; k < 50; ++k) m.row(k) << v[k], 2 * v[k];
  const auto a = PairedBlockBootstrap(m, {.block = 5, .seed = 9});
  const auto b = PairedBlockBootstrap(m, {.block = 5, .seed = 9});
  EXPECT_EQ(a[0].lower, b[0].lower);
  EXPECT_EQ(a[1].upper, b[1].upper);
  // The second column is twice the first in every resample, so are its bounds.
  EXPECT_NEAR(a[1].lower, 2 * a[0].lower, 1e-12);
  EXPECT_NEAR(a[1].upper, 2 * a[0].upper, 1e-12);
}

TEST(PairedBootstrapTest, BadInputIsRefused) {
  EXPECT_THROW(PairedBlockBootstrap(Eigen::MatrixXd(0, 1), {}), std::invalid_argument);
  Eigen::MatrixXd nan = Eigen::MatrixXd::Zero(5, 1);
  nan(2, 0) = std::nan("");
  EXPECT_THROW(PairedBlockBootstrap(nan, {}), std::invalid_argument);
  EXPECT_THROW(PairedBlockBootstrap(Eigen::MatrixXd::Zero(5, 1), {.level = 0.4}), std::invalid_argument);
  EXPECT_THROW(PairedBlockBootstrap(Eigen::MatrixXd::Zero(5, 1), {.block = 0}), std::invalid_argument);
}

TEST(PairedBootstrapTest, BlockLengthFollowsTheCorrelationTime) {
  EXPECT_EQ(BlockLengthFor(4.0, 0.25, 128), 16);
  EXPECT_EQ(BlockLengthFor(4.0, 0.25, 10), 5);  // at most half the items
  EXPECT_EQ(BlockLengthFor(4.0, 10.0, 128), 1);
}

}  // namespace
}  // namespace nanotune::data
