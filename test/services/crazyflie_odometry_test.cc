// The Crazyflie's tick on the host's clock, and the samples the bridge refuses
// (services/crazyflie_odometry.h). The clock is fed packets whose true host times are
// known: a drone clock with an offset and a drift, and a latency drawn like the fake's
// (uniform [0, J] ms, in order), at 100 Hz.
#include "services/crazyflie_odometry.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace nanotune::services {
namespace {

constexpr int64_t kBoot = 1'700'000'000'000'000;  // host utime of tick 0

struct Residuals {
  double max_abs_us = 0.0, p95_abs_us = 0.0, mean_us = 0.0;
};

// Maps `seconds` of 100 Hz packets; residual = mapped minus true host time of the tick,
// skipping the first `settle_s` (the envelope is still filling).
Residuals MapUnderJitter(double jitter_ms, double drift_ppm, double seconds, double settle_s, uint32_t seed) {
  TickClock clock;
  std::mt19937 random(seed);
  std::uniform_real_distribution<double> latency(0.0, jitter_ms * 1000.0);
  std::vector<double> residuals;
  double last_arrival = 0.0;
  for (int64_t k = 0; k < static_cast<int64_t>(seconds * 100); ++k) {
    const double host_since_boot_us = 10'000.0 * static_cast<double>(k);
    const int64_t tick_us = static_cast<int64_t>(std::floor(host_since_boot_us * (1.0 + drift_ppm * 1e-6) / 1000.0)) * 1000;
    const double arrival = std::max(last_arrival, host_since_boot_us + 300.0 + latency(random));  // 0.3 ms on the air
    last_arrival = arrival;
    const int64_t mapped = clock.Map(tick_us, kBoot + static_cast<int64_t>(arrival));
    if (host_since_boot_us >= settle_s * 1e6) residuals.push_back(static_cast<double>(mapped - kBoot) - host_since_boot_us);
  }
  Residuals r;
  std::vector<double> magnitudes;
  for (double v : residuals) {
    magnitudes.push_back(std::abs(v));
    r.mean_us += v / static_cast<double>(residuals.size());
  }
  std::sort(magnitudes.begin(), magnitudes.end());
  r.max_abs_us = magnitudes.back();
  r.p95_abs_us = magnitudes[magnitudes.size() * 95 / 100];
  return r;
}

TEST(TickClock, UnderTwentyMillisecondsOfJitterItMapsTicksWithinTwoMilliseconds) {
  // Receive time minus tick spreads over 20 ms; its lower envelope is the air time
  // (0.3 ms) plus the tick's 1 ms rounding at most, so the bound is that, not the jitter.
  const Residuals r = MapUnderJitter(20.0, 0.0, 30.0, 1.0, 7);
  std::cerr << "jitter 20 ms: |residual| p95 " << r.p95_abs_us << " us, max " << r.max_abs_us << " us, mean "
            << r.mean_us << " us\n";
  EXPECT_LT(r.max_abs_us, 2000.0);
  EXPECT_GT(r.mean_us, -1000.0);  // the envelope can only be late, by the air time, never early by much
}

TEST(TickClock, ADriftingDroneClockIsFollowed) {
  // 200 ppm over the 20 s window is 4 ms: an offset-only envelope would lag by that.
  const Residuals r = MapUnderJitter(10.0, -200.0, 60.0, 6.0, 11);
  std::cerr << "jitter 10 ms, drift -200 ppm: |residual| p95 " << r.p95_abs_us << " us, max " << r.max_abs_us << " us\n";
  EXPECT_LT(r.max_abs_us, 2000.0);
  const Residuals fast = MapUnderJitter(10.0, 200.0, 60.0, 6.0, 12);
  EXPECT_LT(fast.max_abs_us, 2000.0);
}

CrazyflieSample At(int64_t tick_ms, double yaw_deg = 0.0) {
  CrazyflieSample s;
  s.tick_ms = tick_ms;
  s.receive_us = kBoot + tick_ms * 1000 + 500;
  s.x = 1.0;
  s.y = -2.0;
  s.z = 0.5;
  s.yaw_deg = yaw_deg;
  return s;
}

TEST(CrazyflieOdometry, ConvertsUnitsAndCountsDroppedTicks) {
  CrazyflieOdometry odometry;
  std::vector<nanotune_msgs::odometry_t> out;
  for (int64_t tick : {1000, 1010, 1020, 1050}) {
    const auto m = odometry.Convert(At(tick, 90.0));
    ASSERT_TRUE(m.has_value());
    out.push_back(*m);
  }
  EXPECT_EQ(odometry.counters().at("dropped"), 2);  // 1030 and 1040
  EXPECT_EQ(odometry.counters().at("published"), 4);
  EXPECT_DOUBLE_EQ(out[0].yaw, std::numbers::pi / 2);
  EXPECT_EQ(out[0].x, 1.0);
  EXPECT_EQ(out[3].utime - out[2].utime, 30'000);
  EXPECT_EQ(out[0].utime, kBoot + 1'000'500);
}

TEST(CrazyflieOdometry, YawIsWrappedToTheHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(YawDegreesToRadians(180.0), std::numbers::pi);
  EXPECT_DOUBLE_EQ(YawDegreesToRadians(-180.0), std::numbers::pi);
  EXPECT_NEAR(YawDegreesToRadians(359.0), -std::numbers::pi / 180.0, 1e-12);
  EXPECT_NEAR(YawDegreesToRadians(-90.0), -std::numbers::pi / 2, 1e-12);
}

TEST(CrazyflieOdometry, RefusesRepeatedStaleNonFiniteAndOutOfRangeSamples) {
  CrazyflieOdometry odometry;
  ASSERT_TRUE(odometry.Convert(At(5000)));
  EXPECT_FALSE(odometry.Convert(At(5000)));  // the same packet twice
  EXPECT_FALSE(odometry.Convert(At(4950)));  // older than the last one
  CrazyflieSample bad = At(5010);
  bad.z = std::nan("");
  EXPECT_FALSE(odometry.Convert(bad));
  bad = At(5020);
  bad.x = 5000.0;
  EXPECT_FALSE(odometry.Convert(bad));
  bad = At(5030);
  bad.vy = -1e9;
  EXPECT_FALSE(odometry.Convert(bad));
  bad = At(5040, 720.0);
  EXPECT_FALSE(odometry.Convert(bad));
  EXPECT_TRUE(odometry.Convert(At(5050)));
  const auto& c = odometry.counters();
  EXPECT_EQ(c.at("repeated"), 1);
  EXPECT_EQ(c.at("stale"), 1);
  EXPECT_EQ(c.at("refused_non_finite"), 1);
  EXPECT_EQ(c.at("refused_out_of_range"), 3);
  EXPECT_EQ(c.at("published"), 2);
  EXPECT_EQ(c.at("reboots"), 0);
}

TEST(CrazyflieOdometry, ARebootStartsANewStreamOnANewClockAndUtimesKeepIncreasing) {
  CrazyflieOdometry odometry;
  std::optional<nanotune_msgs::odometry_t> before;
  for (int64_t tick = 60'000; tick < 62'000; tick += 10) before = odometry.Convert(At(tick));
  // The drone reboots 1 s after its last packet: tick 0 is now at host 63 s after the old boot.
  const int64_t new_boot = kBoot + 63'000'000;
  CrazyflieSample after = At(1500);
  after.receive_us = new_boot + 1'500'000 + 500;
  const auto first = odometry.Convert(after);
  ASSERT_TRUE(first && before);
  EXPECT_EQ(odometry.counters().at("reboots"), 1);
  EXPECT_EQ(first->utime, new_boot + 1'500'500);
  EXPECT_GT(first->utime, before->utime);
  EXPECT_EQ(first->yaw_rate, 0.0);  // no difference across streams
}

TEST(CrazyflieOdometry, TheTwentyFourBitTickWrapsWithoutAReboot) {
  CrazyflieOdometry odometry;
  const int64_t wrap = int64_t{1} << 24;
  const auto a = odometry.Convert(At(wrap - 10));
  CrazyflieSample next = At(0);
  next.receive_us = kBoot + wrap * 1000 + 500;
  const auto b = odometry.Convert(next);
  ASSERT_TRUE(a && b);
  EXPECT_EQ(odometry.counters().at("reboots"), 0);
  EXPECT_EQ(b->utime - a->utime, 10'000);
}

TEST(CrazyflieOdometry, ParsesTheLinksSampleLinesAndNothingElse) {
  const auto s = ParseSampleLine("S 1234 1700000000000000 0.5 -1.25 1.0 -179.5 0.1 nan 0.0");
  ASSERT_TRUE(s);
  EXPECT_EQ(s->tick_ms, 1234);
  EXPECT_EQ(s->yaw_deg, -179.5);
  EXPECT_TRUE(std::isnan(s->vy));
  EXPECT_FALSE(ParseSampleLine("S 1234 17 0.5 -1.25 1.0 -179.5 0.1 0.2"));        // a value short
  EXPECT_FALSE(ParseSampleLine("S 1234 17 0.5 -1.25 1.0 -179.5 0.1 0.2 0 9"));    // one too many
  EXPECT_FALSE(ParseSampleLine("S 1234 17 0.5 x 1.0 -179.5 0.1 0.2 0"));
  EXPECT_FALSE(ParseSampleLine("C udp://127.0.0.1:19850"));
}

}  // namespace
}  // namespace nanotune::services
