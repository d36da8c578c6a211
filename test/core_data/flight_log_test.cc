#include "core/data/flight_log.h"

#include <sys/stat.h>
#include <unistd.h>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>

#include <nanotune_msgs/image_t.hpp>
#include <nanotune_msgs/mocap_pose_t.hpp>
#include <nanotune_msgs/odometry_t.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/data/lcm_messages.h"
#include "test/common/flight_test_util.h"

namespace nanotune::data {
namespace {

namespace fs = std::filesystem;
using geometry::Pose4d;
using testing::EventPlaces;
using testing::kFirstUtime;
using testing::kFramePeriodUs;
using testing::RawLogWriter;
using testing::ScratchDir;
using testing::SyntheticFlight;
using ::testing::HasSubstr;

const FlightChannels kChannels;

int64_t FrameUtime(int index) { return kFirstUtime + index * kFramePeriodUs; }

bool SameBits(double a, double b) { return std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b); }

void ExpectSamePose(const Pose4d& expected, const Pose4d& actual) {
  EXPECT_TRUE(SameBits(expected.x, actual.x)) << expected.x << " vs " << actual.x;
  EXPECT_TRUE(SameBits(expected.y, actual.y)) << expected.y << " vs " << actual.y;
  EXPECT_TRUE(SameBits(expected.z, actual.z)) << expected.z << " vs " << actual.z;
  EXPECT_TRUE(SameBits(expected.phi, actual.phi)) << expected.phi << " vs " << actual.phi;
}

void ExpectSameOptionalPose(const std::optional<Pose4d>& expected,
                            const std::optional<Pose4d>& actual) {
  ASSERT_EQ(expected.has_value(), actual.has_value());
  if (expected) ExpectSamePose(*expected, *actual);
}

void ExpectSameImage(const cv::Mat& expected, const cv::Mat& actual) {
  ASSERT_EQ(actual.type(), CV_8UC1);
  ASSERT_EQ(actual.rows, expected.rows);
  ASSERT_EQ(actual.cols, expected.cols);
  EXPECT_EQ(cv::countNonZero(expected != actual), 0);
}

void ExpectSameSample(const Sample& expected, const Sample& actual) {
  EXPECT_EQ(expected.utime, actual.utime);
  ExpectSameImage(expected.image, actual.image);
  ExpectSamePose(expected.odometry, actual.odometry);
  ExpectSameOptionalPose(expected.drone_truth, actual.drone_truth);
  ExpectSameOptionalPose(expected.subject_truth, actual.subject_truth);
  ExpectSameOptionalPose(expected.label, actual.label);
}

// Expects `read` to hold exactly the samples `kept` of `written`, in order, bit for bit.
void ExpectKeptSamples(const Flight& written, const std::vector<int>& kept, const Flight& read) {
  ASSERT_EQ(read.samples.size(), kept.size());
  for (size_t i = 0; i < kept.size(); ++i) {
    SCOPED_TRACE("sample " + std::to_string(kept[i]));
    ExpectSameSample(written.samples[kept[i]], read.samples[i]);
  }
}

// Expects an issue about the event on `channel` at `utime` whose message contains `text`.
void ExpectIssue(const LogIssue& issue, const std::string& channel, int64_t utime,
                 const std::string& text = "") {
  EXPECT_EQ(issue.channel, channel) << issue.message;
  EXPECT_EQ(issue.utime, utime) << issue.message;
  EXPECT_THAT(issue.message, HasSubstr(text));
}

// A synthetic flight written to a log, and where its events are in the file (four
// per sample: camera, odometry, drone mocap, subject mocap).
struct WrittenFlight {
  Flight flight;
  std::string path;
  std::vector<testing::EventPlace> places;
};

WrittenFlight WriteSynthetic(const ScratchDir& dir, const std::string& name, int samples) {
  WrittenFlight written{SyntheticFlight(samples), dir.File(name), {}};
  WriteFlightLog(written.flight, written.path);
  written.places = EventPlaces(written.path);
  EXPECT_EQ(written.places.size(), 4u * samples);
  return written;
}

nanotune_msgs::image_t GrayFrame(int64_t utime, int width, int height) {
  nanotune_msgs::image_t image{};
  image.utime = utime;
  image.width = width;
  image.height = height;
  image.pixel_format = nanotune_msgs::image_t::GRAY8;
  image.stride = width;
  image.size = width * height;
  image.data.assign(image.size, 128);
  return image;
}

nanotune_msgs::odometry_t Odometry(int64_t utime, double x) {
  nanotune_msgs::odometry_t odometry{};
  odometry.utime = utime;
  odometry.x = x;
  return odometry;
}

nanotune_msgs::mocap_pose_t Mocap(int64_t utime, const std::string& body, double x, double y,
                                  double yaw) {
  nanotune_msgs::mocap_pose_t pose{};
  pose.utime = utime;
  pose.body = body;
  pose.x = x;
  pose.y = y;
  pose.yaw = yaw;
  return pose;
}

TEST(FlightLogTest, RoundTripIsBitIdentical) {
  ScratchDir dir;
  Flight flight = SyntheticFlight(6);
  flight.samples[2].subject_truth.reset();  // a sample without subject mocap
  flight.samples[2].label.reset();
  flight.samples[4].drone_truth.reset();  // and one without drone mocap
  flight.samples[4].label.reset();
  const std::string path = dir.File("round_trip.lcmlog");
  WriteFlightLog(flight, path);

  const FlightLogReadResult read = ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  EXPECT_EQ(read.flight.name, "round_trip");
  ExpectKeptSamples(flight, {0, 1, 2, 3, 4, 5}, read.flight);
  // Nothing but the log is left in the folder (the temporary name was renamed).
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
}

// The operator's holds come back as written, in order, from the event before the
// first frame they cover; a hold that is not a statement (ends before it begins, NaN,
// a subject 20 m away) or overlaps an earlier one is reported and skipped, and the
// writer refuses such holds before writing anything.
TEST(FlightLogTest, HoldsRoundTripAndBadOnesAreReported) {
  ScratchDir dir;
  Flight flight = SyntheticFlight(6);
  flight.holds = {{FrameUtime(0), FrameUtime(2), Pose4d{1.5, 0.0, 0.0, 0.0}},
                  {FrameUtime(3) + 1, FrameUtime(5), Pose4d{1.2, -0.1, 0.05, 3.0}}};
  const std::string path = dir.File("holds.lcmlog");
  WriteFlightLog(flight, path);
  const FlightLogReadResult read = ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.holds.size(), 2u);
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(read.flight.holds[k].utime_begin, flight.holds[k].utime_begin);
    EXPECT_EQ(read.flight.holds[k].utime_end, flight.holds[k].utime_end);
    ExpectSamePose(flight.holds[k].pose, read.flight.holds[k].pose);
  }
  std::vector<std::string> order;
  for (const auto& place : EventPlaces(path)) order.push_back(place.channel);
  EXPECT_EQ(order.front(), kChannels.hold);
  EXPECT_EQ(std::count(order.begin(), order.end(), kChannels.hold), 2);

  Flight bad = flight;
  bad.holds[1].utime_begin = FrameUtime(2);  // overlaps the first
  EXPECT_THAT([&] { WriteFlightLog(bad, dir.File("overlap.lcmlog")); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("begins before hold 0 ends")));
  EXPECT_FALSE(fs::exists(dir.File("overlap.lcmlog")));

  const std::string raw = dir.File("raw.lcmlog");
  {
    RawLogWriter log(raw);
    const auto hold = [](int64_t begin, int64_t end, double x, double phi) {
      return HoldMessage(begin, {begin, end, Pose4d{x, 0.0, 0.0, phi}});
    };
    log.Write(kChannels.hold, FrameUtime(0), hold(FrameUtime(0), FrameUtime(1), 1.5, 0.0));
    log.Write(kChannels.hold, FrameUtime(1), hold(FrameUtime(1), FrameUtime(2), 1.5, 0.0));  // overlaps
    log.Write(kChannels.hold, FrameUtime(2), hold(FrameUtime(3), FrameUtime(2), 1.5, 0.0));  // ends first
    log.Write(kChannels.hold, FrameUtime(2), hold(FrameUtime(3), FrameUtime(4), std::nan(""), 0.0));
    log.Write(kChannels.hold, FrameUtime(2), hold(FrameUtime(3), FrameUtime(4), 20.0, 0.0));
    for (int k = 0; k < 3; ++k) {
      log.Write(kChannels.camera, FrameUtime(k), FrameMessage(testing::PatternImage(k), FrameUtime(k), k));
      log.Write(kChannels.odometry, FrameUtime(k), OdometryMessage(FrameUtime(k), Pose4d{0.0, 0.0, 1.0, 0.0}));
    }
  }
  const FlightLogReadResult mixed = ReadFlightLog(raw);
  ASSERT_EQ(mixed.flight.holds.size(), 1u);
  EXPECT_EQ(mixed.flight.holds[0].utime_end, FrameUtime(1));
  ASSERT_EQ(mixed.issues.size(), 4u);
  EXPECT_THAT(mixed.issues[0].message, HasSubstr("before it begins"));
  EXPECT_THAT(mixed.issues[1].message, HasSubstr("NaN"));
  EXPECT_THAT(mixed.issues[2].message, HasSubstr("20.000000 m from the drone"));
  EXPECT_THAT(mixed.issues[3].message, HasSubstr("begins before the previous hold ends"));
  EXPECT_EQ(mixed.flight.samples.size(), 3u);
}

TEST(FlightLogTest, AcceptsFramesThatAreNotContinuous) {
  ScratchDir dir;
  Flight flight = SyntheticFlight(1);
  cv::Mat wide(kFrameHeight, kFrameWidth + 8, CV_8UC1, cv::Scalar(9));
  flight.samples[0].image.copyTo(wide(cv::Rect(4, 0, kFrameWidth, kFrameHeight)));
  const cv::Mat original = flight.samples[0].image;
  flight.samples[0].image = wide(cv::Rect(4, 0, kFrameWidth, kFrameHeight));
  ASSERT_FALSE(flight.samples[0].image.isContinuous());
  WriteFlightLog(flight, dir.File("view.lcmlog"));
  const FlightLogReadResult read = ReadFlightLog(dir.File("view.lcmlog"));
  ASSERT_EQ(read.flight.samples.size(), 1u);
  ExpectSameImage(original, read.flight.samples[0].image);
}

TEST(FlightLogTest, LogHasOneEventPerStreamWithTheSampleUtime) {
  ScratchDir dir;
  const Flight flight = SyntheticFlight(3);
  const std::string path = dir.File("events.lcmlog");
  WriteFlightLog(flight, path);

  std::vector<LogIssue> issues;
  std::vector<std::pair<std::string, int64_t>> events;
  std::vector<nanotune_msgs::odometry_t> odometry;
  ForEachLogEvent(
      path,
      [&](const LogEventView& event) {
        events.emplace_back(std::string(event.channel), event.timestamp);
        if (event.channel == kChannels.odometry) {
          nanotune_msgs::odometry_t message{};
          ASSERT_GT(message.decode(event.data, 0, event.size), 0);
          EXPECT_EQ(message.utime, event.timestamp);
          odometry.push_back(message);
        }
      },
      issues);
  EXPECT_TRUE(issues.empty());
  ASSERT_EQ(events.size(), 12u);
  for (int i = 0; i < 3; ++i) {
    const int64_t utime = FrameUtime(i);
    EXPECT_EQ(events[4 * i + 0], std::make_pair(kChannels.camera, utime));
    EXPECT_EQ(events[4 * i + 1], std::make_pair(kChannels.odometry, utime));
    EXPECT_EQ(events[4 * i + 2], std::make_pair(kChannels.drone_mocap, utime));
    EXPECT_EQ(events[4 * i + 3], std::make_pair(kChannels.subject_mocap, utime));
  }
  // Velocities by finite differences: the synthetic odometry moves (0.5, -0.25, 0.1) m
  // and 0.2 rad every 0.25 s, i.e. (2, -1, 0.4) m/s and 0.8 rad/s; zero at the start.
  ASSERT_EQ(odometry.size(), 3u);
  EXPECT_EQ(odometry[0].vx, 0.0);
  EXPECT_EQ(odometry[0].yaw_rate, 0.0);
  for (int i = 1; i < 3; ++i) {
    EXPECT_NEAR(odometry[i].vx, 2.0, 1e-12);
    EXPECT_NEAR(odometry[i].vy, -1.0, 1e-12);
    EXPECT_NEAR(odometry[i].vz, 0.4, 1e-12);
    EXPECT_NEAR(odometry[i].yaw_rate, 0.8, 1e-12);
  }
}

TEST(FlightLogTest, LabelIsTheSubjectSeenFromTheDrone) {
  ScratchDir dir;
  Flight flight = SyntheticFlight(1);
  // The drone at (1, 0) looks along world +y; the subject 2 m ahead of it, at (1, 2),
  // faces the same way. Rotating the world offset (0, 2) by -pi/2 gives (2, 0) in the
  // drone frame, and the headings differ by 0.
  flight.samples[0].drone_truth = Pose4d{1.0, 0.0, 0.0, std::numbers::pi / 2};
  flight.samples[0].subject_truth = Pose4d{1.0, 2.0, 0.0, std::numbers::pi / 2};
  flight.samples[0].label.reset();
  WriteFlightLog(flight, dir.File("label.lcmlog"));
  const FlightLogReadResult read = ReadFlightLog(dir.File("label.lcmlog"));
  ASSERT_EQ(read.flight.samples.size(), 1u);
  ASSERT_TRUE(read.flight.samples[0].label.has_value());
  const Pose4d& label = *read.flight.samples[0].label;
  EXPECT_NEAR(label.x, 2.0, 1e-12);
  EXPECT_NEAR(label.y, 0.0, 1e-12);
  EXPECT_NEAR(label.z, 0.0, 1e-12);
  EXPECT_NEAR(label.phi, 0.0, 1e-12);
}

TEST(FlightLogTest, OtherChannelNamesRoundTripAndMustBeDistinct) {
  ScratchDir dir;
  FlightChannels renamed;
  renamed.camera = "CAM";
  renamed.odometry = "ODOM";
  renamed.drone_mocap = "VICON_CF";
  renamed.subject_mocap = "VICON_HEAD";
  const Flight flight = SyntheticFlight(2);
  const std::string path = dir.File("renamed.lcmlog");
  WriteFlightLog(flight, path, renamed);
  ExpectKeptSamples(flight, {0, 1}, ReadFlightLog(path, renamed).flight);
  // With the default names, nothing in this log is a frame.
  EXPECT_TRUE(ReadFlightLog(path).flight.samples.empty());

  FlightChannels clash = renamed;
  clash.subject_mocap = clash.drone_mocap;
  EXPECT_THROW(WriteFlightLog(flight, dir.File("clash.lcmlog"), clash), std::invalid_argument);
  FlightChannels unnamed = renamed;
  unnamed.camera.clear();
  EXPECT_THROW(WriteFlightLog(flight, dir.File("unnamed.lcmlog"), unnamed), std::invalid_argument);
}

std::string FileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST(FlightLogTest, StreamingWriterWritesTheSameFileOnlyWhenClosed) {
  ScratchDir dir;
  const Flight flight = SyntheticFlight(3);
  WriteFlightLog(flight, dir.File("whole.lcmlog"));
  const std::string path = dir.File("streamed.lcmlog");
  FlightLogWriter writer(path);
  writer.Append(flight.samples[0]);
  writer.Append(flight.samples[1]);
  EXPECT_THROW(writer.Append(flight.samples[0]), std::invalid_argument);  // goes back in time
  writer.Append(flight.samples[2]);
  EXPECT_FALSE(fs::exists(path));
  writer.Close();
  EXPECT_EQ(writer.samples_written(), 3);
  ASSERT_TRUE(fs::exists(path));
  EXPECT_EQ(FileBytes(path), FileBytes(dir.File("whole.lcmlog")));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 2);
}

TEST(FlightLogTest, StreamingWriterDestroyedBeforeCloseLeavesNothing) {
  ScratchDir dir;
  {
    FlightLogWriter writer(dir.File("abandoned.lcmlog"));
    writer.Append(SyntheticFlight(1).samples[0]);
  }
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(FlightLogTest, RefusesToOverwriteAnExistingFile) {
  ScratchDir dir;
  const std::string path = dir.File("exists.lcmlog");
  { std::ofstream(path) << "keep me"; }
  try {
    WriteFlightLog(SyntheticFlight(2), path);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path));
  }
  EXPECT_EQ(FileBytes(path), "keep me");
}

TEST(FlightLogTest, FailedWriteLeavesNoFile) {
  ScratchDir dir;
  Flight flight = SyntheticFlight(3);
  flight.samples[1].image = cv::Mat(10, 10, CV_8UC1);  // not a Frontnet frame
  const std::string path = dir.File("bad.lcmlog");
  EXPECT_THROW(WriteFlightLog(flight, path), std::invalid_argument);
  flight = SyntheticFlight(3);
  flight.samples[2].odometry.y = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(WriteFlightLog(flight, path), std::invalid_argument);
  EXPECT_THROW(WriteFlightLog(SyntheticFlight(2), dir.File("no_such_dir/x.lcmlog")),
               std::runtime_error);
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(FlightLogTest, TruncatedLogKeepsTheSamplesBeforeTheCut) {
  ScratchDir dir;
  const WrittenFlight log = WriteSynthetic(dir, "truncated.lcmlog", 5);
  // Cut the file in the middle of sample 3's frame: its events are 12..15.
  ASSERT_EQ(log.places[12].channel, kChannels.camera);
  testing::TruncateFile(log.path, log.places[12].offset + 5000);

  const FlightLogReadResult read = ReadFlightLog(log.path);
  ExpectKeptSamples(log.flight, {0, 1, 2}, read.flight);
  ASSERT_EQ(read.issues.size(), 1u);
  // The last good event is sample 2's subject mocap.
  ExpectIssue(read.issues[0], kChannels.subject_mocap, FrameUtime(2), "truncated");
  EXPECT_THAT(read.issues[0].message, HasSubstr(std::to_string(log.places[12].offset)));
}

TEST(FlightLogTest, LogCutInsideAHeaderIsReported) {
  ScratchDir dir;
  const WrittenFlight log = WriteSynthetic(dir, "cut_header.lcmlog", 2);
  testing::TruncateFile(log.path, log.places[4].offset + 2);  // two bytes of sample 1's magic
  const FlightLogReadResult read = ReadFlightLog(log.path);
  ExpectKeptSamples(log.flight, {0}, read.flight);
  ASSERT_EQ(read.issues.size(), 1u);
  ExpectIssue(read.issues[0], kChannels.subject_mocap, FrameUtime(0));
}

TEST(FlightLogTest, CorruptBytesInTheMiddleLoseOnlyTheDamagedStretch) {
  ScratchDir dir;
  WrittenFlight log = WriteSynthetic(dir, "corrupt.lcmlog", 5);
  // Sample 2's frame event (index 8): wreck its header (magic and lengths).
  testing::OverwriteBytes(log.path, log.places[8].offset + 1, 30, 0x5A);

  const FlightLogReadResult read = ReadFlightLog(log.path);
  // Sample 2 has no frame any more. LCM's reader also drops the event before a
  // damaged header (sample 1's subject mocap), so sample 1 has no subject or label.
  log.flight.samples[1].subject_truth.reset();
  log.flight.samples[1].label.reset();
  ExpectKeptSamples(log.flight, {0, 1, 3, 4}, read.flight);
  ASSERT_EQ(read.issues.size(), 1u);
  ExpectIssue(read.issues[0], kChannels.drone_mocap, FrameUtime(1), "damaged");
  EXPECT_THAT(read.issues[0].message,
              HasSubstr("resumed at " + kChannels.odometry + " at utime " +
                        std::to_string(FrameUtime(2))));
}

TEST(FlightLogTest, CorruptLengthFieldIsSkipped) {
  ScratchDir dir;
  const WrittenFlight log = WriteSynthetic(dir, "length.lcmlog", 4);
  // Sample 1's frame event (index 4): a data length of about 2 GB.
  testing::OverwriteBytes(log.path, log.places[4].offset + 24, 4, 0x7F);
  const FlightLogReadResult read = ReadFlightLog(log.path);
  ExpectKeptSamples(log.flight, {0, 2, 3}, read.flight);
  ASSERT_EQ(read.issues.size(), 1u);
  ExpectIssue(read.issues[0], kChannels.subject_mocap, FrameUtime(0));
}

TEST(FlightLogTest, FrameOfTheWrongSizeOrFormatIsReportedAndSkipped) {
  ScratchDir dir;
  const std::string path = dir.File("sizes.lcmlog");
  {
    RawLogWriter log(path);
    for (int i = 0; i < 4; ++i) {
      const int64_t utime = FrameUtime(i);
      nanotune_msgs::image_t frame = GrayFrame(utime, kFrameWidth, kFrameHeight);
      if (i == 1) frame = GrayFrame(utime, 80, 48);
      if (i == 2) frame.pixel_format = 7;
      log.Write(kChannels.camera, utime, frame);
      log.Write(kChannels.odometry, utime, Odometry(utime, i));
    }
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  ASSERT_EQ(read.flight.samples.size(), 2u);
  EXPECT_EQ(read.flight.samples[0].utime, FrameUtime(0));
  EXPECT_EQ(read.flight.samples[1].utime, FrameUtime(3));
  EXPECT_EQ(read.flight.samples[1].odometry.x, 3.0);
  ASSERT_EQ(read.issues.size(), 2u);
  ExpectIssue(read.issues[0], kChannels.camera, FrameUtime(1), "80x48");
  ExpectIssue(read.issues[1], kChannels.camera, FrameUtime(2), "pixel format 7");
}

TEST(FlightLogTest, NanOdometryIsReportedAndItsFrameSkipped) {
  ScratchDir dir;
  const std::string path = dir.File("nan.lcmlog");
  {
    RawLogWriter log(path);
    for (int i = 0; i < 3; ++i) {
      const int64_t utime = FrameUtime(i);
      log.Write(kChannels.camera, utime, GrayFrame(utime, kFrameWidth, kFrameHeight));
      log.Write(kChannels.odometry, utime,
                Odometry(utime, i == 1 ? std::numeric_limits<double>::quiet_NaN() : 1.0));
      nanotune_msgs::mocap_pose_t subject = Mocap(utime, "subject", 2.0, 0.0, 0.0);
      if (i == 2) subject.yaw = std::numeric_limits<double>::infinity();
      log.Write(kChannels.subject_mocap, utime, subject);
    }
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  ASSERT_EQ(read.flight.samples.size(), 2u);
  EXPECT_EQ(read.flight.samples[0].utime, FrameUtime(0));
  EXPECT_TRUE(read.flight.samples[0].subject_truth.has_value());
  EXPECT_EQ(read.flight.samples[1].utime, FrameUtime(2));
  EXPECT_FALSE(read.flight.samples[1].subject_truth.has_value());
  // The NaN odometry, the infinite yaw, and the frame left without odometry (the
  // previous odometry is 250 ms older).
  ASSERT_EQ(read.issues.size(), 3u);
  ExpectIssue(read.issues[0], kChannels.odometry, FrameUtime(1), "NaN");
  ExpectIssue(read.issues[1], kChannels.subject_mocap, FrameUtime(2));
  ExpectIssue(read.issues[2], kChannels.camera, FrameUtime(1));
}

TEST(FlightLogTest, UndecodableMessageIsReported) {
  ScratchDir dir;
  const std::string path = dir.File("wrong_type.lcmlog");
  {
    RawLogWriter log(path);
    log.Write(kChannels.camera, FrameUtime(0), GrayFrame(FrameUtime(0), kFrameWidth, kFrameHeight));
    log.Write(kChannels.odometry, FrameUtime(0), Odometry(FrameUtime(0), 1.0));
    // An odometry message where a frame should be, and three stray bytes.
    log.Write(kChannels.camera, FrameUtime(1), Odometry(FrameUtime(1), 1.0));
    log.WriteBytes(kChannels.drone_mocap, FrameUtime(1), {1, 2, 3});
    log.Write(kChannels.odometry, FrameUtime(1), Odometry(FrameUtime(1), 2.0));
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  EXPECT_EQ(read.flight.samples.size(), 1u);
  ASSERT_EQ(read.issues.size(), 2u);
  ExpectIssue(read.issues[0], kChannels.camera, FrameUtime(1), "image_t");
  EXPECT_EQ(read.issues[1].channel, kChannels.drone_mocap);
}

// The bytes of `message` with the big-endian int32 at `offset` replaced by `value`.
template <typename Message>
std::vector<uint8_t> EncodedWithInt32(const Message& message, int offset, int32_t value) {
  std::vector<uint8_t> bytes(message.getEncodedSize());
  message.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  const auto bits = static_cast<uint32_t>(value);
  for (int k = 0; k < 4; ++k) bytes[offset + k] = static_cast<uint8_t>(bits >> (24 - 8 * k));
  return bytes;
}

// LCM's decoders trust length fields: a negative frame size made the whole log
// unreadable ("vector::_M_default_append"), a mocap body length of 0 threw from
// string::assign. Such an event is one skipped event, like any other that does not decode.
TEST(FlightLogTest, ANegativeOrImpossibleLengthFieldSkipsOnlyThatEvent) {
  ScratchDir dir;
  const std::string path = dir.File("lengths.lcmlog");
  // The size field of image_t follows the fingerprint (8), utime (8), seq (8) and four
  // int32 fields; the body length of mocap_pose_t the fingerprint and utime.
  constexpr int kImageSizeOffset = 40, kBodyLengthOffset = 16;
  {
    RawLogWriter log(path);
    for (int i = 0; i < 4; ++i) {
      const int64_t utime = FrameUtime(i);
      const nanotune_msgs::image_t frame = GrayFrame(utime, kFrameWidth, kFrameHeight);
      if (i == 1) {
        log.WriteBytes(kChannels.camera, utime, EncodedWithInt32(frame, kImageSizeOffset, -1));
      } else if (i == 2) {
        log.WriteBytes(kChannels.camera, utime, EncodedWithInt32(frame, kImageSizeOffset, 1 << 30));
      } else {
        log.Write(kChannels.camera, utime, frame);
      }
      log.Write(kChannels.odometry, utime, Odometry(utime, i));
      const nanotune_msgs::mocap_pose_t subject = Mocap(utime, "subject", 2.0, 0.0, 0.0);
      if (i == 3) {
        log.WriteBytes(kChannels.subject_mocap, utime, EncodedWithInt32(subject, kBodyLengthOffset, 0));
      } else {
        log.Write(kChannels.subject_mocap, utime, subject);
      }
    }
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  ASSERT_EQ(read.flight.samples.size(), 2u);
  EXPECT_EQ(read.flight.samples[0].utime, FrameUtime(0));
  EXPECT_TRUE(read.flight.samples[0].subject_truth.has_value());
  EXPECT_EQ(read.flight.samples[1].utime, FrameUtime(3));
  EXPECT_EQ(read.flight.samples[1].odometry.x, 3.0);
  EXPECT_FALSE(read.flight.samples[1].subject_truth.has_value());
  ASSERT_EQ(read.issues.size(), 3u);
  ExpectIssue(read.issues[0], kChannels.camera, FrameUtime(1), "says -1 bytes");
  ExpectIssue(read.issues[1], kChannels.camera, FrameUtime(2), "image_t");
  ExpectIssue(read.issues[2], kChannels.subject_mocap, FrameUtime(3), "mocap_pose_t");
}

TEST(FlightLogTest, PosesAreMatchedWithinFiftyMillisecondsBeforeTheFrame) {
  ScratchDir dir;
  const std::string path = dir.File("matching.lcmlog");
  const int64_t frame = FrameUtime(0);
  {
    RawLogWriter log(path);
    log.Write(kChannels.odometry, frame - 40'000, Odometry(frame - 40'000, 1.0));
    log.Write(kChannels.odometry, frame - 20'000, Odometry(frame - 20'000, 2.0));  // latest
    log.Write(kChannels.drone_mocap, frame - 50'000, Mocap(frame - 50'000, "drone", 0, 0, 0));
    log.Write(kChannels.subject_mocap, frame - 50'001, Mocap(frame - 50'001, "subject", 1, 0, 0));
    log.Write(kChannels.camera, frame, GrayFrame(frame, kFrameWidth, kFrameHeight));
    // Events after the frame are never used for it.
    log.Write(kChannels.odometry, frame + 1, Odometry(frame + 1, 3.0));
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.samples.size(), 1u);
  const Sample& sample = read.flight.samples[0];
  EXPECT_EQ(sample.odometry.x, 2.0);
  EXPECT_TRUE(sample.drone_truth.has_value());      // exactly 50 ms old
  EXPECT_FALSE(sample.subject_truth.has_value());   // 50.001 ms old
  EXPECT_FALSE(sample.label.has_value());
}

TEST(FlightLogTest, FileThatIsNotALogThrowsNamingIt) {
  ScratchDir dir;
  const std::string path = dir.File("notes.txt");
  { std::ofstream(path) << "these are not the events you are looking for\n"; }
  try {
    ReadFlightLog(path);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path));
    EXPECT_THAT(e.what(), HasSubstr("not an LCM log"));
  }
  EXPECT_THROW(ReadFlightLog(dir.File("missing.lcmlog")), std::runtime_error);
}

TEST(FlightLogTest, PoseOutsidePhysicalBoundsIsReportedAndSkipped) {
  ScratchDir dir;
  const std::string path = dir.File("far.lcmlog");
  {
    RawLogWriter log(path);
    for (int i = 0; i < 2; ++i) {
      const int64_t utime = FrameUtime(i);
      log.Write(kChannels.camera, utime, GrayFrame(utime, kFrameWidth, kFrameHeight));
      log.Write(kChannels.odometry, utime, Odometry(utime, 1.0));
      log.Write(kChannels.subject_mocap, utime, Mocap(utime, "subject", i == 1 ? 1e300 : 2.0, 0.0, 0.0));
    }
  }
  const FlightLogReadResult read = ReadFlightLog(path);
  ASSERT_EQ(read.flight.samples.size(), 2u);
  EXPECT_TRUE(read.flight.samples[0].subject_truth.has_value());
  EXPECT_FALSE(read.flight.samples[1].subject_truth.has_value());  // 1e300 m is never a label
  ASSERT_EQ(read.issues.size(), 1u);
  ExpectIssue(read.issues[0], kChannels.subject_mocap, FrameUtime(1), "outside the physical bounds");
}

TEST(FlightLogTest, UnreadableFileIsReportedAsUnreadable) {
  ScratchDir dir;
  const std::string path = dir.File("locked.lcmlog");
  WriteFlightLog(SyntheticFlight(2), path);
  ASSERT_EQ(::chmod(path.c_str(), 0), 0);
  ASSERT_EQ(::chmod(dir.path().c_str(), 0755), 0);  // the folder is searchable, the file is not readable
  // Tests often run as root, for whom permissions do not apply: read as "nobody" then.
  const bool root = ::geteuid() == 0;
  if (root) {
    ASSERT_EQ(::seteuid(65534), 0);
  }
  std::string message;
  try {
    ReadFlightLog(path);
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  if (root) {
    ASSERT_EQ(::seteuid(0), 0);
  }
  EXPECT_THAT(message, HasSubstr("cannot be read"));
  EXPECT_THAT(message, HasSubstr(path));
  EXPECT_THAT(message, ::testing::Not(HasSubstr("not an LCM log")));
}

TEST(FlightLogTest, EmptyFlightRoundTrips) {
  ScratchDir dir;
  Flight empty;
  WriteFlightLog(empty, dir.File("empty.lcmlog"));
  const FlightLogReadResult read = ReadFlightLog(dir.File("empty.lcmlog"));
  EXPECT_TRUE(read.flight.samples.empty());
  EXPECT_TRUE(read.issues.empty());
}

TEST(FlightLogTest, FramePngNamesAreZeroPaddedUtimes) {
  EXPECT_EQ(FramePngName(1234567), "000001234567.png");
  EXPECT_EQ(FramePngName(0), "000000000000.png");
}

TEST(FlightLogTest, WriteFramePngsWritesOneLosslessPngPerSample) {
  ScratchDir dir;
  const Flight flight = SyntheticFlight(4);
  const fs::path out = dir.path() / "frames";
  EXPECT_EQ(WriteFramePngs(flight, out.string(), false), 4);
  for (int i = 0; i < 4; ++i) {
    // kFirstUtime = 1,000,000 us and 250,000 us apart.
    const fs::path file = out / ("00000" + std::to_string(1000000 + 250000 * i) + ".png");
    ASSERT_TRUE(fs::exists(file)) << file;
    const cv::Mat image = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
    ExpectSameImage(flight.samples[i].image, image);
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(out), fs::directory_iterator()), 4);
  // A second run refuses, naming the first file, unless told to overwrite.
  try {
    WriteFramePngs(flight, out.string(), false);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("000001000000.png"));
  }
  EXPECT_EQ(WriteFramePngs(flight, out.string(), true), 4);
}

}  // namespace
}  // namespace nanotune::data
