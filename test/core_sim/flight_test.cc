// Whole simulated flights: determinism by seed (whatever the thread count), the
// spans of the labels, subject-still intervals and the domain shift.

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/data/flight_info.h"
#include "core/data/label_setup.h"
#include "core/sim/simulator.h"

namespace nanotune::sim {
namespace {

FlightSpec ShortSpec(Domain domain, int subject, uint64_t seed, double duration_s = 8.0) {
  FlightSpec spec;
  spec.domain = domain;
  spec.subject = subject;
  spec.duration_s = duration_s;
  spec.rate_hz = 4.0;
  spec.seed = seed;
  return spec;
}

void ExpectIdentical(const data::Flight& a, const data::Flight& b) {
  ASSERT_EQ(a.samples.size(), b.samples.size());
  for (size_t i = 0; i < a.samples.size(); ++i) {
    const data::Sample& sa = a.samples[i];
    const data::Sample& sb = b.samples[i];
    ASSERT_EQ(sa.utime, sb.utime);
    ASSERT_EQ(cv::countNonZero(sa.image != sb.image), 0) << "frame " << i;
    ASSERT_EQ(sa.label->Vector(), sb.label->Vector());
    ASSERT_EQ(sa.odometry.Vector(), sb.odometry.Vector());
    ASSERT_EQ(sa.drone_truth->Vector(), sb.drone_truth->Vector());
  }
}

TEST(SimFlightTest, SameSeedGivesTheSameBitsWithOneOrTwoThreads) {
  for (Domain domain : {Domain::kSim, Domain::kField}) {
    FlightSpec spec = ShortSpec(domain, domain == Domain::kField ? 2 : 0, 42);
    spec.threads = 1;
    const data::Flight one_thread = SimulateFlight(spec);
    spec.threads = 2;
    const data::Flight two_threads = SimulateFlight(spec);
    ExpectIdentical(one_thread, two_threads);
    // Another seed is another flight.
    spec.seed = 43;
    const data::Flight other = SimulateFlight(spec);
    EXPECT_GT(cv::countNonZero(other.samples[5].image != one_thread.samples[5].image), 1000);
  }
}

TEST(SimFlightTest, SamplesAreCompleteAndTimed) {
  const data::Flight flight = SimulateFlight(ShortSpec(Domain::kField, 1, 5, 10.0));
  ASSERT_EQ(flight.samples.size(), 40u);  // 10 s at 4 Hz
  EXPECT_NEAR(flight.duration_s(), 9.75, 1e-9);
  for (size_t i = 0; i < flight.samples.size(); ++i) {
    const data::Sample& s = flight.samples[i];
    EXPECT_EQ(s.image.type(), CV_8UC1);
    EXPECT_EQ(s.image.rows, data::kFrameHeight);
    EXPECT_EQ(s.image.cols, data::kFrameWidth);
    ASSERT_TRUE(s.drone_truth && s.subject_truth && s.label);
    if (i > 0) {
      EXPECT_EQ(s.utime - flight.samples[i - 1].utime, 250'000);
    }
    // The label is the subject seen from the drone.
    const geometry::Pose4d expected = s.drone_truth->Between(*s.subject_truth);
    EXPECT_NEAR((s.label->Vector() - expected.Vector()).norm(), 0.0, 1e-12);
  }
}

TEST(SimFlightTest, BadSpecsAreRejected) {
  FlightSpec spec = ShortSpec(Domain::kSim, 0, 1);
  spec.rate_hz = 0.0;
  EXPECT_THROW(SimulateFlight(spec), std::invalid_argument);
  spec = ShortSpec(Domain::kSim, 4, 1);
  EXPECT_THROW(SimulateFlight(spec), std::invalid_argument);
  spec = ShortSpec(Domain::kSim, 0, 1);
  spec.camera.width = 320;
  EXPECT_THROW(SimulateFlight(spec), std::invalid_argument);
  EXPECT_THROW(ParseDomain("real"), std::invalid_argument);
  spec = ShortSpec(Domain::kField, 1, 1);
  spec.hold_s = spec.duration_s + 1.0;
  EXPECT_THROW(SimulateFlight(spec), std::invalid_argument);
}

// The cooperative scenario: the flight states kStatedHoldPose over its first hold_s,
// and that is what the subject holds: it stands still (its head sways 1 cm) while the
// hovering drone wobbles by tens of cm, and the stated pose, carried from the hover
// point to each frame by the drone's true motion (data::HoldTargets with perfect
// odometry), is each frame's label within what an operator's "1.5 m ahead, facing it,
// at camera height" could promise: 0.15 m, 0.15 rad.
TEST(SimFlightTest, AHoldStatesThePoseTheSubjectHolds) {
  for (int subject = 1; subject <= 3; ++subject) {
    FlightSpec spec = ShortSpec(Domain::kField, subject, 60 + subject, 30.0);
    spec.hold_s = 10.0;
    spec.odometry = OdometryNoise::Perfect();
    const data::Flight flight = SimulateFlight(spec);
    ASSERT_EQ(flight.holds.size(), 1u);
    const data::SubjectHold& hold = flight.holds[0];
    EXPECT_EQ(hold.utime_begin, flight.samples.front().utime);
    EXPECT_EQ(hold.utime_end, hold.utime_begin + 10'000'000);
    EXPECT_EQ(hold.pose.Vector(), kStatedHoldPose.Vector());
    const std::vector<int> all = [&] {
      std::vector<int> frames(flight.samples.size());
      std::iota(frames.begin(), frames.end(), 0);
      return frames;
    }();
    const std::vector<int> held = data::HeldFrames(flight, all);
    ASSERT_EQ(held.size(), 41u) << "4 Hz over 10 s, both ends";
    EXPECT_EQ(held.front(), 0);
    const geometry::Pose4d start = *flight.samples.front().subject_truth;
    for (const geometry::TaskTarget& target : data::HoldTargets(flight, held)) {
      const data::Sample& sample = flight.samples[target.frame];
      EXPECT_LT((sample.subject_truth->Vector().head<3>() - start.Vector().head<3>()).norm(), 0.03);
      EXPECT_LT(std::abs(geometry::WrapAngle(sample.subject_truth->phi - start.phi)), 0.01);
      EXPECT_LT((target.target.Vector().head<3>() - sample.label->Vector().head<3>()).cwiseAbs().maxCoeff(), 0.15)
          << "subject " << subject << " frame " << target.frame;
      EXPECT_LT(std::abs(geometry::WrapAngle(target.target.phi - sample.label->phi)), 0.15)
          << "subject " << subject << " frame " << target.frame;
    }
  }
  FlightSpec plain = ShortSpec(Domain::kField, 1, 61, 30.0);
  EXPECT_TRUE(SimulateFlight(plain).holds.empty());
}

// Labels over a long flight of each domain: the spans of the real data set
// (x about 0.5..3 m, y across the image, z about -1..1 m, phi the full circle),
// with the follower's bias: the subject is seen from the front most of the time.
TEST(SimFlightTest, LabelsSpanTheExpectedRanges) {
  for (Domain domain : {Domain::kSim, Domain::kField}) {
    const data::Flight flight = SimulateFlight(ShortSpec(domain, domain == Domain::kField ? 3 : 0, 11, 300.0));
    std::vector<double> xs, ys, zs;
    std::array<int, 8> phi_octants{};
    int in_view = 0;
    for (const data::Sample& s : flight.samples) {
      const geometry::Pose4d& l = *s.label;
      xs.push_back(l.x);
      ys.push_back(l.y);
      zs.push_back(l.z);
      ++phi_octants[std::clamp(static_cast<int>(std::floor((l.phi + M_PI) / (M_PI / 4))), 0, 7)];
      // Inside the 90 x 62 degree field of view.
      if (l.x > 0 && std::abs(l.y / l.x) < 1.0 && std::abs(l.z / l.x) < 0.6) ++in_view;
    }
    std::sort(xs.begin(), xs.end());
    std::sort(ys.begin(), ys.end());
    std::sort(zs.begin(), zs.end());
    const auto quantile = [](const std::vector<double>& v, double q) { return v[static_cast<size_t>(q * (v.size() - 1))]; };
    SCOPED_TRACE(DomainName(domain));
    EXPECT_GT(xs.front(), 0.3);
    EXPECT_LT(xs.back(), 3.6);
    EXPECT_LT(quantile(xs, 0.05), 1.2);
    EXPECT_GT(quantile(xs, 0.95), 1.9);
    EXPECT_LT(quantile(ys, 0.05), -0.4);
    EXPECT_GT(quantile(ys, 0.95), 0.4);
    EXPECT_GT(zs.front(), -1.2);
    EXPECT_LT(zs.back(), 1.2);
    EXPECT_LT(quantile(zs, 0.05), -0.1);
    EXPECT_GT(quantile(zs, 0.95), 0.3);
    for (int octant = 0; octant < 8; ++octant) EXPECT_GE(phi_octants[octant], 4) << "phi octant " << octant;
    const int front = phi_octants[3] + phi_octants[4], back = phi_octants[0] + phi_octants[7];
    EXPECT_GT(front, 2 * back);
    EXPECT_GT(in_view, 0.8 * flight.samples.size());
  }
}

TEST(SimFlightTest, FieldSubjectsHaveStillIntervalsAndAlsoMove) {
  for (int subject : {1, 2, 3}) {
    const data::Flight flight = SimulateFlight(ShortSpec(Domain::kField, subject, 21, 120.0));
    // The paper's criterion: speed <= 0.1 m/s for >= 1 s.
    const std::vector<data::StillInterval> intervals = data::FindStillIntervals(flight);
    double still_s = 0.0, max_speed = 0.0;
    for (const data::StillInterval& interval : intervals) still_s += interval.duration_s();
    for (size_t i = 1; i < flight.samples.size(); ++i) {
      const geometry::Pose4d& a = *flight.samples[i - 1].subject_truth;
      const geometry::Pose4d& b = *flight.samples[i].subject_truth;
      max_speed = std::max(max_speed, std::hypot(b.x - a.x, b.y - a.y) / 0.25);
    }
    EXPECT_GE(intervals.size(), 5u) << "subject " << subject;
    EXPECT_GT(still_s, 15.0) << "subject " << subject;
    EXPECT_GT(max_speed, 0.3) << "subject " << subject;  // and walks
  }
}

TEST(SimFlightTest, SegmentsAreConcatenatedInTimeOrder) {
  FlightSpec first = ShortSpec(Domain::kSim, 0, 1, 2.0);
  FlightSpec second = ShortSpec(Domain::kSim, 0, 2, 3.0);
  second.start_utime = first.start_utime + 12'000'000;  // 10 s after the first ends
  const data::Flight flight = SimulateSegments({first, second}, "two");
  ASSERT_EQ(flight.samples.size(), 8u + 12u);
  EXPECT_EQ(flight.name, "two");
  EXPECT_EQ(flight.samples[8].utime, second.start_utime);
  const data::Flight alone = SimulateFlight(second);
  EXPECT_EQ(cv::countNonZero(flight.samples[8].image != alone.samples[0].image), 0);
  // Overlapping segments are refused.
  second.start_utime = first.start_utime + 1'000'000;
  EXPECT_THROW(SimulateSegments({first, second}, "overlap"), std::invalid_argument);
}

TEST(SimFlightTest, PaperPresetHasThePaperShape) {
  const std::vector<PresetFile> files = PaperPreset();
  ASSERT_EQ(files.size(), 8u);  // and sim2real_subject{1,2,3} (sim2real_test.cc)
  auto frames = [](const PresetFile& f) {
    double n = 0;
    for (const FlightSpec& s : f.segments) n += s.duration_s * s.rate_hz;
    return n;
  };
  EXPECT_EQ(files[0].file_name, "sim_train.lcmlog");
  EXPECT_EQ(frames(files[0]), 20000);
  EXPECT_EQ(files[1].file_name, "sim_val.lcmlog");
  EXPECT_EQ(frames(files[1]), 2000);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(files[2 + i].file_name, "field_subject" + std::to_string(i + 1) + ".lcmlog");
    EXPECT_EQ(frames(files[2 + i]), 1600);  // 400 s at 4 Hz
    EXPECT_EQ(files[2 + i].segments[0].domain, Domain::kField);
    EXPECT_EQ(files[2 + i].segments[0].room_seed, files[2].segments[0].room_seed);
    EXPECT_EQ(frames(files[5 + i]), 1600);
  }
}

// The domains share every geometric convention (camera, drone, head point): a field
// flight given the sim room and the sim camera is the sim flight of the same subject
// and seed, label for label and pixel for pixel.
TEST(SimFlightTest, OnlyTheRoomTheCameraAndThePeopleDependOnTheDomain) {
  FlightSpec field = ShortSpec(Domain::kField, 2, 11, 4.0);
  field.room_domain = Domain::kSim;
  field.sensor_domain = Domain::kSim;
  const data::Flight a = SimulateFlight(field);
  const data::Flight b = SimulateFlight(ShortSpec(Domain::kSim, 2, 11, 4.0));
  ASSERT_EQ(a.samples.size(), b.samples.size());
  for (size_t k = 0; k < a.samples.size(); ++k) {
    EXPECT_EQ(a.samples[k].label->x, b.samples[k].label->x);
    EXPECT_EQ(a.samples[k].label->z, b.samples[k].label->z);
    EXPECT_EQ(a.samples[k].label->phi, b.samples[k].label->phi);
    EXPECT_EQ(cv::countNonZero(a.samples[k].image != b.samples[k].image), 0) << k;
  }
  // The field camera alone changes the pixels, not the labels.
  field.sensor_domain.reset();
  const data::Flight c = SimulateFlight(field);
  EXPECT_EQ(c.samples[3].label->z, b.samples[3].label->z);
  EXPECT_GT(cv::countNonZero(c.samples[3].image != b.samples[3].image), 1000);
}

}  // namespace
}  // namespace nanotune::sim
