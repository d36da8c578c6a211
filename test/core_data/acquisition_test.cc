#include "core/data/acquisition.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace nanotune::data {
namespace {

using ::testing::HasSubstr;

// Seconds of [a, b] that fall in [t0, t1].
double Overlap(double a, double b, double t0, double t1) {
  return std::max(0.0, std::min(b, t1) - std::max(a, t0));
}

// A flight of `frames` frames at `rate_hz`. The subject walks along x at 0.5 m/s except
// while still in [10, 20] s (a real still phase) and [30, 30.5] s (too short to count).
Flight MakeFlight(int frames, double rate_hz) {
  Flight flight;
  flight.name = "synthetic";
  for (int k = 0; k < frames; ++k) {
    Sample s;
    const double t = k / rate_hz;
    s.utime = std::llround(t * 1e6);
    s.odometry = {0.1 * t, 0.0, 1.4, 0.0};
    s.drone_truth = s.odometry;
    const double moving_time = t - Overlap(0, t, 10, 20) - Overlap(0, t, 30, 30.5);
    s.subject_truth = geometry::Pose4d{0.5 * moving_time, 1.0, 1.7, 3.0};
    s.label = s.drone_truth->Between(*s.subject_truth);
    flight.samples.push_back(s);
  }
  return flight;
}

TEST(AcquisitionTest, DefaultProtocolOnA4HzFlight) {
  const Flight flight = MakeFlight(1200, 4.0);  // 300 s
  const std::vector<FineTuneSplit> folds = AcquireFineTuneFolds(flight, AcquisitionOptions{});
  ASSERT_EQ(folds.size(), 3u);
  std::set<int> starts;
  for (const FineTuneSplit& split : folds) {
    starts.insert(split.segment_begin);
    // 128 s at 4 Hz in a 4 Hz flight: 512 consecutive frames.
    ASSERT_EQ(split.finetune.size(), 512u);
    EXPECT_EQ(split.segment_end - split.segment_begin, 512);
    for (size_t k = 0; k < split.finetune.size(); ++k) {
      EXPECT_EQ(split.finetune[k], split.segment_begin + static_cast<int>(k));
    }
    // No frame in both sets; every test frame is more than 100 frames from the segment.
    for (const int t : split.test) {
      EXPECT_TRUE(t < split.segment_begin - 100 || t >= split.segment_end + 100) << t;
      EXPECT_FALSE(std::binary_search(split.finetune.begin(), split.finetune.end(), t));
    }
    // Everything outside segment and gaps is test: 1200 - 512 - gaps actually present.
    const int before = std::max(0, split.segment_begin - 100);
    const int after = std::max(0, 1200 - split.segment_end - 100);
    EXPECT_EQ(static_cast<int>(split.test.size()), before + after);
    EXPECT_LE(split.segment_end - split.segment_begin, 900);  // 75% of 1200
  }
  EXPECT_EQ(starts.size(), 3u) << "folds must use different segments";
}

TEST(AcquisitionTest, SameSeedSameFoldsDifferentSeedDifferentFolds) {
  const Flight flight = MakeFlight(1200, 4.0);
  AcquisitionOptions options;
  options.seed = 7;
  const auto a = AcquireFineTuneFolds(flight, options);
  const auto b = AcquireFineTuneFolds(flight, options);
  options.seed = 8;
  const auto c = AcquireFineTuneFolds(flight, options);
  for (int f = 0; f < 3; ++f) EXPECT_EQ(a[f].segment_begin, b[f].segment_begin);
  EXPECT_FALSE(a[0].segment_begin == c[0].segment_begin && a[1].segment_begin == c[1].segment_begin &&
               a[2].segment_begin == c[2].segment_begin);
}

TEST(AcquisitionTest, LowerRateTakesEveryOtherFrameAndSmallerSizeStopsEarly) {
  const Flight flight = MakeFlight(1200, 4.0);
  AcquisitionOptions options;
  options.rate_hz = 2.0;
  options.size = 100;
  const FineTuneSplit split = AcquireFineTuneSplit(flight, options, 300);
  ASSERT_EQ(split.finetune.size(), 100u);
  for (size_t k = 0; k < split.finetune.size(); ++k) {
    EXPECT_EQ(split.finetune[k], 300 + 2 * static_cast<int>(k));
  }
  // The whole 128 s segment is withheld from the test set, not just the 50 s sampled.
  EXPECT_EQ(split.segment_end, 300 + 512);
  EXPECT_EQ(split.test.front(), 0);
  EXPECT_EQ(split.test[199], 199);
  EXPECT_EQ(split.test[200], 300 + 512 + 100);
}

TEST(AcquisitionTest, HigherRateFlightUsesFramesNearestTheSamplingTimes) {
  const Flight flight = MakeFlight(30 * 300, 30.0);  // 300 s at 30 Hz
  AcquisitionOptions options;
  options.folds = 1;
  const FineTuneSplit split = AcquireFineTuneFolds(flight, options).front();
  ASSERT_EQ(split.finetune.size(), 512u);
  const int64_t t0 = flight.samples[split.segment_begin].utime;
  for (size_t k = 0; k < split.finetune.size(); ++k) {
    const double error_s = std::abs((flight.samples[split.finetune[k]].utime - t0) * 1e-6 - k * 0.25);
    EXPECT_LE(error_s, 1.0 / 60.0 + 1e-6) << k;
  }
  EXPECT_EQ(split.segment_end - split.segment_begin, 128 * 30);
}

TEST(AcquisitionTest, SeventyFivePercentCapLimitsTheSegment) {
  // 600 frames: 75% is 450 < 512, so a 128 s segment at 4 Hz is impossible.
  try {
    AcquireFineTuneFolds(MakeFlight(600, 4.0), AcquisitionOptions{});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("450"));
    EXPECT_THAT(e.what(), HasSubstr("duration <= 112.5 s"));
  }
  // 700 frames: cap 525 >= 512 and one side has room for the gap and test frames.
  const auto folds = AcquireFineTuneFolds(MakeFlight(700, 4.0), AcquisitionOptions{});
  for (const FineTuneSplit& split : folds) {
    EXPECT_LE(split.segment_end - split.segment_begin, 525);
    EXPECT_FALSE(split.test.empty());
  }
}

TEST(AcquisitionTest, ImpossibleRequestsSayWhatIsPossible) {
  const Flight flight = MakeFlight(1200, 4.0);
  AcquisitionOptions too_big;
  too_big.size = 600;
  try {
    AcquireFineTuneFolds(flight, too_big);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("4 Hz x 128 s = 512 frames"));
  }
  AcquisitionOptions too_fast;
  too_fast.rate_hz = 8.0;
  EXPECT_THAT([&] { AcquireFineTuneFolds(flight, too_fast); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("rate <= 4 Hz")));
  AcquisitionOptions too_many_folds;
  too_many_folds.folds = 1000;
  EXPECT_THAT([&] { AcquireFineTuneFolds(flight, too_many_folds); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("use at most")));
  // Start 688 ends at the last frame (1199); start 689 would need a frame at 300 s.
  EXPECT_NO_THROW(AcquireFineTuneSplit(flight, AcquisitionOptions{}, 688));
  EXPECT_THROW(AcquireFineTuneSplit(flight, AcquisitionOptions{}, 689), std::invalid_argument);
}

TEST(AcquisitionTest, HugeRatesAndDurationsDoNotOverflowTheSizeCheck) {
  const Flight flight = MakeFlight(1200, 4.0);
  AcquisitionOptions fast;
  fast.rate_hz = 1e9;  // 1e9 Hz x 128 s overflows an int: the size check must not wrap
  EXPECT_THAT([&] { AcquireFineTuneFolds(flight, fast); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  ::testing::AllOf(HasSubstr("rate <= 4 Hz"), ::testing::Not(HasSubstr("-2147483648")))));
  AcquisitionOptions endless;
  endless.duration_s = std::numeric_limits<double>::infinity();
  EXPECT_THROW(AcquireFineTuneFolds(flight, endless), std::invalid_argument);
}

TEST(AcquisitionTest, PairsAreDtApartInsideTheFineTuneSet) {
  const Flight flight = MakeFlight(1200, 4.0);
  const FineTuneSplit split = AcquireFineTuneSplit(flight, AcquisitionOptions{}, 200);
  const auto pairs = PairsAtDelta(flight, split.finetune, split.finetune, 2.0);
  // 512 frames, 8 frames = 2 s: the last 8 have no partner.
  ASSERT_EQ(pairs.size(), 504u);
  for (const FrameIndexPair& p : pairs) {
    EXPECT_EQ(flight.samples[p.j].utime - flight.samples[p.i].utime, 2000000);
    EXPECT_TRUE(std::binary_search(split.finetune.begin(), split.finetune.end(), p.j));
  }
  // At 1 Hz acquisition a 2 s dt is every second sampled frame.
  AcquisitionOptions slow;
  slow.rate_hz = 1.0;
  slow.size = 128;
  const FineTuneSplit sparse = AcquireFineTuneSplit(flight, slow, 200);
  const auto sparse_pairs = PairsAtDelta(flight, sparse.finetune, sparse.finetune, 2.0);
  EXPECT_EQ(sparse_pairs.size(), 126u);
  EXPECT_EQ(sparse_pairs.front(), (FrameIndexPair{200, 208}));
}

TEST(AcquisitionTest, DtLongerThanTheSegmentIsRejected) {
  const Flight flight = MakeFlight(1200, 4.0);
  const FineTuneSplit split = AcquireFineTuneSplit(flight, AcquisitionOptions{}, 200);
  EXPECT_THAT([&] { PairsAtDelta(flight, split.finetune, split.finetune, 200.0); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("dt <= 127.8 s")));
  EXPECT_THROW(PairsAtDelta(flight, split.finetune, split.finetune, 0.0), std::invalid_argument);
}

TEST(AcquisitionTest, SubjectStillFramesNeedOneSecondBelowTheSpeedLimit) {
  const Flight flight = MakeFlight(1200, 4.0);
  // Central differences: frame 40 (t = 10 s) still sees the walk at frame 39; frames
  // 41..79 see only still neighbours; frame 80 (t = 20 s) sees frame 81 moving. The
  // half-second stop at 30 s leaves a single frame of zero speed: too short.
  const std::vector<FrameRun> runs = SubjectStillRuns(flight);
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0], (FrameRun{41, 80}));
  const std::vector<double> speeds = SubjectSpeeds(flight);
  EXPECT_NEAR(speeds[10], 0.5, 1e-9);
  EXPECT_NEAR(speeds[40], 0.25, 1e-9);
  std::vector<int> window;
  for (int k = 0; k < 60; ++k) window.push_back(k);
  const std::vector<int> still = SubjectStillFrames(flight, window);
  ASSERT_EQ(still.size(), 19u);  // frames 41..59
  EXPECT_EQ(still.front(), 41);
}

TEST(AcquisitionTest, RandomStillSubsetsAreSeededAndBounded) {
  const Flight flight = MakeFlight(1200, 4.0);
  std::vector<int> all;
  for (int k = 0; k < 1200; ++k) all.push_back(k);
  const std::vector<int> still = SubjectStillFrames(flight, all);
  const std::vector<int> a = RandomSubset(still, 32, 5, "subject-still frames");
  EXPECT_EQ(a, RandomSubset(still, 32, 5, "subject-still frames"));
  EXPECT_NE(a, RandomSubset(still, 32, 6, "subject-still frames"));
  EXPECT_EQ(std::set<int>(a.begin(), a.end()).size(), 32u);
  EXPECT_TRUE(std::is_sorted(a.begin(), a.end()));
  for (int f : a) EXPECT_TRUE(std::binary_search(still.begin(), still.end(), f));
  EXPECT_THAT([&] { RandomSubset(still, 128, 5, "subject-still frames"); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  HasSubstr("requested 128 subject-still frames but only 39")));
}

TEST(AcquisitionTest, SpeedsNeedSubjectTruth) {
  Flight flight = MakeFlight(20, 4.0);
  flight.samples[3].subject_truth.reset();
  EXPECT_THAT([&] { SubjectSpeeds(flight); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("frame 3")));
}

TEST(AcquisitionTest, ASubjectTurningOnTheSpotIsNotStill) {
  // The subject stands at one place for 40 s, turning at 0.5 rad/s from 10 to 20 s.
  Flight flight = MakeFlight(160, 4.0);
  for (int k = 0; k < 160; ++k) {
    const double t = k / 4.0;
    flight.samples[k].subject_truth = geometry::Pose4d{2.0, 1.0, 1.7, geometry::WrapAngle(0.5 * Overlap(0, t, 10, 20))};
  }
  const std::vector<double> turn = SubjectTurnRates(flight);
  EXPECT_NEAR(turn[60], 0.5, 1e-9);
  EXPECT_NEAR(turn[20], 0.0, 1e-12);
  // Heading bound 0.1 rad/s: still before and after the turn, not during it
  // (frame 40 at t = 10 s sees the turn start at frame 41; frame 80 sees frame 79).
  EXPECT_EQ(SubjectStillRuns(flight), (std::vector<FrameRun>{{0, 40}, {81, 160}}));
  // The paper's criterion alone (speed only) calls the whole flight still.
  EXPECT_EQ(SubjectStillRuns(flight, {.max_turn_rate_radps = -1}), (std::vector<FrameRun>{{0, 160}}));
}

TEST(AcquisitionTest, PairsWithinRunsNeverCrossARunsEnd) {
  const Flight flight = MakeFlight(1200, 4.0);
  std::vector<int> all;
  for (int k = 0; k < 1200; ++k) all.push_back(k);
  const std::vector<FrameRun> runs = {{41, 80}, {100, 110}};
  const std::vector<FrameIndexPair> pairs = PairsWithinRuns(flight, all, all, runs, 2.0);
  // Run [41, 80): firsts 41..71 find a frame 8 later inside; [100, 110) firsts 100, 101.
  ASSERT_EQ(pairs.size(), 31u + 2u);
  for (const FrameIndexPair& p : pairs) {
    EXPECT_EQ(p.j - p.i, 8);
    const bool first_run = p.i >= 41 && p.j < 80, second_run = p.i >= 100 && p.j < 110;
    EXPECT_TRUE(first_run || second_run) << p.i << ", " << p.j;
  }
  EXPECT_TRUE(PairsWithinRuns(flight, all, all, runs, 12.0).empty());  // the longer run lasts 9.5 s
}

TEST(AcquisitionTest, KnownStillRunsNeedTheSubjectsMotionCapture) {
  Flight flight = MakeFlight(200, 4.0);
  ASSERT_TRUE(KnownStillRuns(flight).has_value());
  EXPECT_EQ(*KnownStillRuns(flight), SubjectStillRuns(flight));
  flight.samples[7].subject_truth.reset();
  EXPECT_FALSE(KnownStillRuns(flight).has_value());
}

}  // namespace
}  // namespace nanotune::data
