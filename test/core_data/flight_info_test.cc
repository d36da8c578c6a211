#include "core/data/flight_info.h"

#include <gtest/gtest.h>

#include "core/data/flight_log.h"
#include "test/common/flight_test_util.h"

namespace nanotune::data {
namespace {

using geometry::Pose4d;

// 21 samples at 4 Hz (t = 0 .. 5 s) with the drone at the origin facing +x, so each
// label equals the subject's pose. The subject walks at 0.5 m/s (0.125 m per frame)
// except for two pauses where it creeps at 0.04 m/s (0.01 m per frame):
//   frames 8..14  (t = 2.0 .. 3.5 s): the subject creeps between these frames;
//   frames 16..18 (t = 4.0 .. 4.5 s): a shorter pause.
// A frame's speed is the central difference over its neighbours (the protocol's
// definition, core/data/acquisition.h), so the end frames of a pause, whose
// neighbour walks, move at (0.125 + 0.01) / 0.5 s = 0.27 m/s, and only the inner
// frames are still: 9..13 (t = 2.25 .. 3.25 s, 1.0 s: counts) and 17 (0 s: too short).
Flight WalkWithPauses() {
  Flight flight;
  flight.name = "walk";
  double x = 0.0, phi = -1.0;
  for (int i = 0; i <= 20; ++i) {
    if (i > 0) {
      const bool creeping = (i >= 9 && i <= 14) || (i >= 17 && i <= 18);
      x += creeping ? 0.01 : 0.125;
      phi += creeping ? 0.0 : 0.1;  // it turns while it walks, not while it creeps
    }
    Sample sample;
    sample.utime = i * 250'000;
    sample.image = testing::PatternImage(i);
    sample.odometry = Pose4d::Identity();
    sample.drone_truth = Pose4d::Identity();
    sample.subject_truth = Pose4d{x, 1.0, 1.5, phi};
    sample.label = sample.drone_truth->Between(*sample.subject_truth);
    flight.samples.push_back(sample);
  }
  return flight;
}

TEST(FlightInfoTest, SummarizesACountedFlight) {
  const FlightInfo info = SummarizeFlight(WalkWithPauses());
  EXPECT_EQ(info.name, "walk");
  EXPECT_EQ(info.frames, 21);
  EXPECT_DOUBLE_EQ(info.duration_s, 5.0);
  EXPECT_EQ(info.first_utime, 0);
  EXPECT_EQ(info.last_utime, 5'000'000);
  EXPECT_DOUBLE_EQ(info.frame_rate_hz, 4.0);
  EXPECT_EQ(info.frames_with_drone_truth, 21);
  EXPECT_EQ(info.frames_with_subject_truth, 21);
  EXPECT_EQ(info.frames_with_label, 21);

  // x: 0 at the start; at the end 20 steps: 6 + 2 creeps of 0.01 m, 12 strides of 0.125 m.
  ASSERT_TRUE(info.label_ranges.has_value());
  EXPECT_DOUBLE_EQ(info.label_ranges->x.min, 0.0);
  EXPECT_NEAR(info.label_ranges->x.max, 12 * 0.125 + 8 * 0.01, 1e-12);
  EXPECT_DOUBLE_EQ(info.label_ranges->y.min, 1.0);
  EXPECT_DOUBLE_EQ(info.label_ranges->y.max, 1.0);
  EXPECT_DOUBLE_EQ(info.label_ranges->z.min, 1.5);
  EXPECT_DOUBLE_EQ(info.label_ranges->z.max, 1.5);
  EXPECT_NEAR(info.label_ranges->phi.min, -1.0, 1e-12);
  EXPECT_NEAR(info.label_ranges->phi.max, 0.2, 1e-12);  // -1 + 0.1 per walking frame (12 of 20)

  ASSERT_EQ(info.still_intervals.size(), 1u);
  EXPECT_EQ(info.still_intervals[0].start_utime, 2'250'000);
  EXPECT_EQ(info.still_intervals[0].end_utime, 3'250'000);
  EXPECT_EQ(info.still_intervals[0].frames, 5);
  EXPECT_DOUBLE_EQ(info.still_intervals[0].duration_s(), 1.0);
  EXPECT_DOUBLE_EQ(info.still_duration_s, 1.0);
  EXPECT_TRUE(info.channels.empty());
}

TEST(FlightInfoTest, StillCriterionIsAdjustable) {
  const Flight flight = WalkWithPauses();
  // No minimum duration: the short pause's single still frame (17, t = 4.25 s) counts.
  const auto short_pauses = FindStillIntervals(flight, {.min_duration_s = 0.0});
  ASSERT_EQ(short_pauses.size(), 2u);
  EXPECT_EQ(short_pauses[1].start_utime, 4'250'000);
  EXPECT_EQ(short_pauses[1].end_utime, 4'250'000);
  EXPECT_EQ(short_pauses[1].frames, 1);
  // Walking at 0.5 m/s and turning at 0.4 rad/s are "still" under bounds of 1: the whole flight.
  const auto everything = FindStillIntervals(flight, {.max_speed_mps = 1.0, .max_turn_rate_radps = 1.0});
  ASSERT_EQ(everything.size(), 1u);
  EXPECT_EQ(everything[0].frames, 21);
}

TEST(FlightInfoTest, MissingSubjectMocapBreaksAStillInterval) {
  Flight flight = WalkWithPauses();
  flight.samples[11].subject_truth.reset();  // splits 8..14 into 8..10 and 12..14
  flight.samples[11].label.reset();
  const FlightInfo info = SummarizeFlight(flight);
  EXPECT_TRUE(info.still_intervals.empty());
  EXPECT_EQ(info.frames_with_subject_truth, 20);
  EXPECT_EQ(info.frames_with_label, 20);
}

TEST(FlightInfoTest, ReadsChannelsAndRatesFromTheLog) {
  testing::ScratchDir dir;
  Flight flight = WalkWithPauses();
  for (int i = 0; i <= 20; i += 2) flight.samples[i].drone_truth.reset();  // 11 of 21
  for (Sample& sample : flight.samples) {
    if (!sample.drone_truth) sample.label.reset();
  }
  const std::string path = dir.File("walk.lcmlog");
  WriteFlightLog(flight, path);

  const FlightInfo info = ReadFlightInfo(path);
  EXPECT_EQ(info.name, "walk");
  EXPECT_EQ(info.frames, 21);
  EXPECT_TRUE(info.issues.empty());
  EXPECT_EQ(info.frames_with_drone_truth, 10);
  EXPECT_EQ(info.frames_with_label, 10);
  ASSERT_EQ(info.channels.size(), 4u);
  const FlightChannels names;
  EXPECT_EQ(info.channels[0].name, names.camera);
  EXPECT_EQ(info.channels[0].events, 21);
  EXPECT_DOUBLE_EQ(info.channels[0].rate_hz(), 4.0);  // 20 intervals over 5 s
  EXPECT_EQ(info.channels[1].name, names.odometry);
  EXPECT_EQ(info.channels[1].events, 21);
  // The drone's mocap exists at the odd frames only: t = 0.25 .. 4.75 s, 10 events,
  // 9 intervals of 0.5 s -> 2 Hz.
  EXPECT_EQ(info.channels[2].name, names.subject_mocap);
  EXPECT_EQ(info.channels[2].events, 21);
  EXPECT_EQ(info.channels[3].name, names.drone_mocap);
  EXPECT_EQ(info.channels[3].events, 10);
  EXPECT_EQ(info.channels[3].first_utime, 250'000);
  EXPECT_EQ(info.channels[3].last_utime, 4'750'000);
  EXPECT_DOUBLE_EQ(info.channels[3].rate_hz(), 2.0);
  ASSERT_EQ(info.still_intervals.size(), 1u);
}

TEST(FlightInfoTest, ChannelWithOneEventHasNoRate) {
  ChannelStats stats{"ONCE", 1, 5, 5};
  EXPECT_EQ(stats.rate_hz(), 0.0);
}

}  // namespace
}  // namespace nanotune::data
