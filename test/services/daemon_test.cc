// The daemon in-process over memq://: poses for frames, exactly the offline poses,
// hostile input counted and never turned into a pose, commands authenticated.
#include <chrono>
#include <cmath>
#include <fstream>

#include <sys/stat.h>

#include <gtest/gtest.h>

#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

using namespace services::testing;

TEST(Daemon, ReplayedFlightGivesExactlyTheOfflinePosesFrameByFrame) {
  const data::Flight flight = ShortFlight(sim::Domain::kSim, 6.0, 3, 1'700'000'000'000'000);
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(InsecureOptions(FreshDir("exact")), &lcm);
  daemon.Start();
  // Frame by frame, timing each from before its publication to its pose's arrival:
  // the daemon's own latency (arrival to publication) lies inside that.
  std::vector<int64_t> round_trip_us;
  for (size_t k = 0; k < flight.samples.size(); ++k) {
    const auto sent = std::chrono::steady_clock::now();
    PublishSample(lcm, flight.samples[k], static_cast<int64_t>(k));
    ASSERT_TRUE(listener.WaitPoses(k + 1)) << "no pose for frame " << k;
    round_trip_us.push_back(
        std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - sent).count());
  }
  daemon.Stop();
  const auto poses = listener.poses();
  ASSERT_EQ(poses.size(), flight.samples.size());

  // Offline: the same network one frame at a time (`nanotune predict --batch 1`), and
  // in batches as `nanotune predict` does by default.
  nn::Network network(nn::ImportOnnx(ShippedModel()));
  std::vector<int> all(flight.samples.size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  const std::vector<geometry::Pose4d> batched = train::PredictFrames(network, flight, all, 32);
  nn::Tensor image(nn::Shape{1, 1, 96, 160});
  for (size_t k = 0; k < poses.size(); ++k) {
    data::FrameToSample(flight.samples[k].image, 0, &image);
    const nn::Tensor output = network.Predict(image);
    const float* p = output.sample(0);
    EXPECT_EQ(poses[k].utime, flight.samples[k].utime);
    EXPECT_EQ(poses[k].frame_seq, static_cast<int64_t>(k));
    EXPECT_EQ(poses[k].x, static_cast<double>(p[0])) << k;
    EXPECT_EQ(poses[k].y, static_cast<double>(p[1])) << k;
    EXPECT_EQ(poses[k].z, static_cast<double>(p[2])) << k;
    EXPECT_EQ(poses[k].phi, geometry::WrapAngle(static_cast<double>(p[3]))) << k;
    // Batches of 32 sum in another order: the same poses to float rounding, not bit for bit.
    EXPECT_NEAR(poses[k].x, batched[k].x, 1e-5) << k;
    EXPECT_NEAR(poses[k].phi, geometry::WrapAngle(batched[k].phi), 1e-5) << k;
    EXPECT_EQ(poses[k].model_id, daemon.live_model_id());
    // A forward pass takes more than a microsecond, and no more than the round trip.
    EXPECT_GT(poses[k].latency_us, 0) << k;
    EXPECT_LE(poses[k].latency_us, round_trip_us[k]) << k;
  }
}

}  // namespace
}  // namespace nanotune::services
