// Odometry noise statistics over many seeds: the x, y and yaw errors are random
// walks (variance sigma^2 * t), z noise is zero-mean with the documented sigma.

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/sim/odometry.h"

namespace nanotune::sim {
namespace {

// A drone hovering at (1, 2, altitude) facing yaw 0.5, sampled at 10 Hz for 100 s.
data::Flight HoveringFlight(double altitude = 1.4) {
  data::Flight flight;
  flight.name = "hover";
  for (int i = 0; i <= 1000; ++i) {
    data::Sample sample;
    sample.utime = 1'000'000 + i * 100'000;
    sample.drone_truth = geometry::Pose4d{1.0, 2.0, altitude, 0.5};
    flight.samples.push_back(sample);
  }
  return flight;
}

TEST(SimOdometryTest, PerfectOdometryIsTheTruth) {
  data::Flight flight = HoveringFlight();
  ApplyOdometryNoise(&flight, OdometryNoise::Perfect(), 7);
  for (const data::Sample& sample : flight.samples) {
    EXPECT_EQ(sample.odometry.x, 1.0);
    EXPECT_EQ(sample.odometry.y, 2.0);
    EXPECT_EQ(sample.odometry.z, 1.4);
    EXPECT_EQ(sample.odometry.phi, 0.5);
  }
}

TEST(SimOdometryTest, RandomWalkVarianceGrowsLinearlyWithTime) {
  const OdometryNoise noise;  // defaults: 0.03 m/sqrt(s) on x and y, 0.009 rad/sqrt(s) on yaw
  constexpr int kSeeds = 400;
  const std::vector<int> checkpoints = {50, 200, 500, 1000};  // samples: t = 5, 20, 50, 100 s
  std::vector<double> sum_x2(checkpoints.size()), sum_y2(checkpoints.size()), sum_yaw2(checkpoints.size());
  const data::Flight truth = HoveringFlight();
  for (int seed = 0; seed < kSeeds; ++seed) {
    data::Flight flight = truth;
    ApplyOdometryNoise(&flight, noise, 1000 + seed);
    // The odometry frame starts on the truth.
    EXPECT_EQ(flight.samples[0].odometry.x, 1.0);
    for (size_t k = 0; k < checkpoints.size(); ++k) {
      const geometry::Pose4d& odometry = flight.samples[checkpoints[k]].odometry;
      sum_x2[k] += std::pow(odometry.x - 1.0, 2);
      sum_y2[k] += std::pow(odometry.y - 2.0, 2);
      sum_yaw2[k] += std::pow(geometry::WrapAngle(odometry.phi - 0.5), 2);
    }
  }
  // Variance / (sigma^2 t) should be 1 at every t. Each variance is estimated
  // from 400 seeds: relative standard error sqrt(2 / 400) = 7%, so 25% is a
  // > 3-sigma tolerance.
  for (size_t k = 0; k < checkpoints.size(); ++k) {
    const double t = checkpoints[k] * 0.1;
    EXPECT_NEAR(sum_x2[k] / kSeeds / (0.03 * 0.03 * t), 1.0, 0.25) << "x at t = " << t;
    EXPECT_NEAR(sum_y2[k] / kSeeds / (0.03 * 0.03 * t), 1.0, 0.25) << "y at t = " << t;
    EXPECT_NEAR(sum_yaw2[k] / kSeeds / (0.009 * 0.009 * t), 1.0, 0.25) << "yaw at t = " << t;
  }
}

struct ZCase {
  double altitude;
  double expected_sigma;  // 0.005 + 0.1 * (z / 4)^8, by hand
};

class SimZNoiseTest : public ::testing::TestWithParam<ZCase> {};

TEST_P(SimZNoiseTest, ZNoiseIsZeroMeanWithTheRangeDependentSigma) {
  const ZCase& c = GetParam();
  const data::Flight truth = HoveringFlight(c.altitude);
  double sum = 0.0, sum2 = 0.0;
  int count = 0;
  for (int seed = 0; seed < 100; ++seed) {
    data::Flight flight = truth;
    ApplyOdometryNoise(&flight, OdometryNoise{}, 5000 + seed);
    for (const data::Sample& sample : flight.samples) {
      sum += sample.odometry.z - c.altitude;
      sum2 += std::pow(sample.odometry.z - c.altitude, 2);
      ++count;
    }
  }
  // 100k samples: the mean is known to sigma / 316; allow 5 standard errors.
  EXPECT_NEAR(sum / count, 0.0, 5.0 * c.expected_sigma / std::sqrt(count));
  EXPECT_NEAR(std::sqrt(sum2 / count) / c.expected_sigma, 1.0, 0.02);
}

INSTANTIATE_TEST_SUITE_P(Altitudes, SimZNoiseTest,
                         ::testing::Values(ZCase{1.4, 0.005 + 0.1 * 2.2519e-4},  // 0.35^8
                                           ZCase{3.6, 0.005 + 0.1 * 0.43047}));  // 0.9^8

TEST(SimOdometryTest, MissingTruthAndNegativeParametersAreRejected) {
  data::Flight flight = HoveringFlight();
  OdometryNoise bad;
  bad.xy_random_walk = -1.0;
  EXPECT_THROW(ApplyOdometryNoise(&flight, bad, 1), std::invalid_argument);
  flight.samples[3].drone_truth.reset();
  EXPECT_THROW(ApplyOdometryNoise(&flight, OdometryNoise{}, 1), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::sim
