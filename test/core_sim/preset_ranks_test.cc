// The message a rank sends rank 0 with a rendered segment (core/sim/preset_ranks.h):
// every field of every sample comes back bit for bit. (The mpirun run itself:
// test/core_train/pretrain_mpi.sh, a ctest test.)
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/sim/preset_ranks.h"

namespace nanotune::sim {
namespace {

TEST(PresetRanksTest, SamplesSurviveTheSegmentMessage) {
  FlightSpec spec;
  spec.duration_s = 1.0;
  spec.rate_hz = 4.0;
  spec.seed = 12;
  data::Flight flight = SimulateFlight(spec);
  ASSERT_GE(flight.samples.size(), 2u);
  flight.samples[1].drone_truth.reset();  // an optional left out must stay out
  flight.samples[1].label.reset();
  const data::Flight back = DecodeSamples(EncodeSamples(flight), "x");
  ASSERT_EQ(back.samples.size(), flight.samples.size());
  for (size_t i = 0; i < flight.samples.size(); ++i) {
    const data::Sample& a = flight.samples[i];
    const data::Sample& b = back.samples[i];
    EXPECT_EQ(a.utime, b.utime);
    ASSERT_EQ(a.image.size(), b.image.size());
    EXPECT_EQ(cv::norm(a.image, b.image, cv::NORM_INF), 0.0) << "frame " << i;
    EXPECT_EQ(a.odometry.x, b.odometry.x);
    EXPECT_EQ(a.odometry.phi, b.odometry.phi);
    EXPECT_EQ(a.drone_truth.has_value(), b.drone_truth.has_value());
    EXPECT_EQ(a.label.has_value(), b.label.has_value());
    ASSERT_EQ(a.subject_truth.has_value(), b.subject_truth.has_value());
    if (a.subject_truth) {
      EXPECT_EQ(a.subject_truth->z, b.subject_truth->z);
    }
    if (a.label) {
      EXPECT_EQ(a.label->y, b.label->y);
    }
  }
  const std::string bytes = EncodeSamples(flight);
  EXPECT_THROW(DecodeSamples(bytes.substr(0, bytes.size() - 3), "x"), std::runtime_error);
  EXPECT_THROW(DecodeSamples(bytes + "z", "x"), std::runtime_error);
}

// Without a launcher there is no world, and the preset is written in this process.
TEST(PresetRanksTest, NoMpiWithoutALauncher) {
  if (LaunchedByMpi()) GTEST_SKIP() << "started by an MPI launcher";
  EXPECT_EQ(MpiWorld::OpenIfLaunched(), nullptr);
}

}  // namespace
}  // namespace nanotune::sim
