// Message intake: every hostile shape of message is rejected with its cause.
#include <cmath>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

#include "services/bounded_queue.h"
#include "services/message_intake.h"

namespace nanotune::services {
namespace {

std::vector<uint8_t> ValidFrameBytes(int64_t utime = 1000) {
  cv::Mat frame(96, 160, CV_8UC1);
  for (int r = 0; r < 96; ++r)
    for (int c = 0; c < 160; ++c) frame.at<uint8_t>(r, c) = static_cast<uint8_t>(r + c);
  return data::EncodeMessage(data::FrameMessage(frame, utime, 7));
}

RejectCause CauseOfFrame(const std::vector<uint8_t>& bytes) {
  RejectCause cause = RejectCause::kCount;
  EXPECT_FALSE(DecodeChecked<nanotune_msgs::image_t>(bytes.data(), static_cast<int>(bytes.size()), &cause));
  return cause;
}

void PutInt32(std::vector<uint8_t>& bytes, size_t at, int32_t value) {
  const uint32_t v = static_cast<uint32_t>(value);
  bytes[at] = v >> 24;
  bytes[at + 1] = (v >> 16) & 255;
  bytes[at + 2] = (v >> 8) & 255;
  bytes[at + 3] = v & 255;
}

TEST(Intake, ValidFrameDecodesToTheSamePixels) {
  const std::vector<uint8_t> bytes = ValidFrameBytes();
  RejectCause cause;
  auto message = DecodeChecked<nanotune_msgs::image_t>(bytes.data(), static_cast<int>(bytes.size()), &cause);
  ASSERT_TRUE(message);
  std::string detail;
  EXPECT_FALSE(ValidateFrame(*message, &detail));
  const cv::Mat image = data::FrameImage(*message);
  EXPECT_EQ(image.at<uint8_t>(10, 20), 30);
  EXPECT_EQ(message->seq, 7);
}

TEST(Intake, TruncatedOversizedAndForeignMessagesAreRejectedByCause) {
  std::vector<uint8_t> bytes = ValidFrameBytes();
  std::vector<uint8_t> truncated(bytes.begin(), bytes.end() - 1);
  EXPECT_EQ(CauseOfFrame(truncated), RejectCause::kTruncated);
  std::vector<uint8_t> oversized = bytes;
  oversized.push_back(0);
  EXPECT_EQ(CauseOfFrame(oversized), RejectCause::kOversized);
  nanotune_msgs::odometry_t odometry{};
  EXPECT_EQ(CauseOfFrame(data::EncodeMessage(odometry)), RejectCause::kWrongFingerprint);
  EXPECT_EQ(CauseOfFrame({}), RejectCause::kTruncated);
}

TEST(Intake, HugeOrNegativeLengthFieldsNeverReachTheDecoder) {
  // image_t: hash 8, utime 8, seq 8, width/height/format/stride 16 -> size at byte 40.
  std::vector<uint8_t> bytes = ValidFrameBytes();
  PutInt32(bytes, 40, 0x7fffffff);
  EXPECT_EQ(CauseOfFrame(bytes), RejectCause::kTruncated);
  PutInt32(bytes, 40, -5);
  EXPECT_EQ(CauseOfFrame(bytes), RejectCause::kUndecodable);

  // daemon_command_t: hash 8, utime 8, then the nonce's length: 0 is no LCM string.
  nanotune_msgs::daemon_command_t command{};
  command.nonce = "n";
  command.command = "status";
  command.args_json = "{}";
  std::vector<uint8_t> cmd = data::EncodeMessage(command);
  PutInt32(cmd, 16, 0);
  RejectCause cause;
  EXPECT_FALSE(DecodeChecked<nanotune_msgs::daemon_command_t>(cmd.data(), static_cast<int>(cmd.size()), &cause));
  EXPECT_EQ(cause, RejectCause::kUndecodable);

  // A NUL inside a string: LCM would decode it, but its encoder (strlen) would cut the
  // string there, so the message could not be passed on as received.
  command.command = "status";
  std::vector<uint8_t> with_nul = data::EncodeMessage(command);
  ASSERT_TRUE(DecodeChecked<nanotune_msgs::daemon_command_t>(with_nul.data(), static_cast<int>(with_nul.size()), &cause));
  with_nul[16 + 4 + 2 + 4 + 2] = 0;  // hash, utime, nonce ("n" + NUL), command's length, "st|a"
  EXPECT_FALSE(DecodeChecked<nanotune_msgs::daemon_command_t>(with_nul.data(), static_cast<int>(with_nul.size()), &cause));
  EXPECT_EQ(cause, RejectCause::kUndecodable);
}

TEST(Intake, WrongFrameFormatsAndNonFiniteFieldsAreRejected) {
  cv::Mat small(48, 80, CV_8UC1, cv::Scalar(1));
  nanotune_msgs::image_t message = data::FrameMessage(small, 1, 0);
  std::string detail;
  EXPECT_EQ(ValidateFrame(message, &detail), RejectCause::kWrongFormat);
  nanotune_msgs::odometry_t odometry{};
  odometry.utime = 1;
  EXPECT_FALSE(ValidateOdometry(odometry, &detail));
  odometry.vz = std::nan("");
  EXPECT_EQ(ValidateOdometry(odometry, &detail), RejectCause::kNotFinite);
  nanotune_msgs::mocap_pose_t mocap{};
  mocap.body = "subject";
  mocap.yaw = INFINITY;
  EXPECT_EQ(ValidateMocap(mocap, &detail), RejectCause::kNotFinite);
  // Finite but unphysical (a corrupt sender): rejected as the flight log reader does.
  mocap.yaw = 0.0;
  mocap.x = 1e300;
  EXPECT_EQ(ValidateMocap(mocap, &detail), RejectCause::kWrongFormat);
  EXPECT_NE(detail.find("outside the physical bounds"), std::string::npos) << detail;
}

TEST(Intake, TimeGoingBackwardsIsRejected) {
  TimeOrderGuard guard;
  EXPECT_TRUE(guard.Accept(10));
  EXPECT_FALSE(guard.Accept(10));
  EXPECT_FALSE(guard.Accept(9));
  EXPECT_TRUE(guard.Accept(11));
}

using Verdict = TimeOrderGuard::Verdict;
using std::chrono::milliseconds;

// The index of the first message `guard` accepts among utimes first, first + step, ...
// arriving 20 ms apart from `t0` (48 Hz would be 21 ms), or -1.
int FirstAccepted(TimeOrderGuard& guard, int64_t first, int64_t step, int count, TimeOrderGuard::Clock::time_point t0) {
  int accepted = -1;
  for (int k = 0; k < count; ++k) {
    const bool ok = TimeOrderGuard::Accepted(guard.Check(first + k * step, t0 + milliseconds(20 * k)));
    if (ok && accepted < 0) accepted = k;
    if (accepted >= 0) {
      EXPECT_TRUE(ok) << "message " << k << " refused after the stream was taken";
    }
  }
  return accepted;
}

TEST(Intake, OneFarFutureMessageHoldsAChannelForAboutASecondOnly) {
  const auto t0 = TimeOrderGuard::Clock::now();
  TimeOrderGuard guard;
  // The first message ever is an outlier: it is the stream until the real one has
  // followed itself for a second (50 messages at 20 ms; 1 s / 20 ms = 50).
  EXPECT_EQ(guard.Check(std::numeric_limits<int64_t>::max(), t0), Verdict::kAccepted);
  const int first = FirstAccepted(guard, 1'000'000, 20'000, 80, t0 + milliseconds(20));
  EXPECT_EQ(first, 50);
  EXPECT_EQ(guard.new_streams(), 1);
}

TEST(Intake, AnOutlierInsideAStreamIsRefusedAndTheStreamGoesOn) {
  const auto t0 = TimeOrderGuard::Clock::now();
  TimeOrderGuard guard;
  EXPECT_EQ(guard.Check(1'000'000, t0), Verdict::kAccepted);
  EXPECT_EQ(guard.Check(std::numeric_limits<int64_t>::max(), t0 + milliseconds(1)), Verdict::kJump);
  EXPECT_EQ(guard.Check(std::numeric_limits<int64_t>::min(), t0 + milliseconds(2)), Verdict::kBackwards);
  EXPECT_EQ(guard.Check(1'020'000, t0 + milliseconds(20)), Verdict::kAccepted);
  EXPECT_EQ(guard.Check(1'020'000 + 600'000'001, t0 + milliseconds(40)), Verdict::kJump);  // > 10 min ahead
  EXPECT_EQ(guard.Check(1'020'000 + 599'000'000, t0 + milliseconds(41)), Verdict::kAccepted);  // a pause
  EXPECT_EQ(guard.new_streams(), 0);
}

TEST(Intake, ARestartedCameraOrAClockStepIsANewStreamWithinASecond) {
  const auto t0 = TimeOrderGuard::Clock::now();
  for (const int64_t restart_at : {int64_t{5'000}, int64_t{3'600'000'000}}) {  // clock back; an hour ahead
    TimeOrderGuard guard;
    EXPECT_EQ(FirstAccepted(guard, 1'000'000'000, 20'000, 10, t0), 0);
    const int first = FirstAccepted(guard, restart_at, 20'000, 80, t0 + milliseconds(200));
    EXPECT_EQ(first, 50) << restart_at;
  }
}

TEST(Intake, TwoInterleavedStreamsKeepTheFirst) {
  const auto t0 = TimeOrderGuard::Clock::now();
  TimeOrderGuard guard;
  int refused = 0;
  for (int k = 0; k < 200; ++k) {
    EXPECT_TRUE(guard.Accept(1'000'000 + k * 20'000));
    refused += !TimeOrderGuard::Accepted(guard.Check(5'000 + k * 20'000, t0 + milliseconds(20 * k)));
  }
  EXPECT_EQ(refused, 200);
}

TEST(Intake, OdometryAndMocapUtimesOutsideTheirRangeAreRejected) {
  std::string detail;
  for (const int64_t utime : {std::numeric_limits<int64_t>::min(), int64_t{-1}, int64_t{0},
                              kMaxMessageUtime + 1, std::numeric_limits<int64_t>::max()}) {
    nanotune_msgs::odometry_t odometry{};
    odometry.utime = utime;
    EXPECT_EQ(ValidateOdometry(odometry, &detail), RejectCause::kWrongFormat) << utime;
    EXPECT_NE(detail.find(std::to_string(utime)), std::string::npos) << detail;
    nanotune_msgs::mocap_pose_t mocap{};
    mocap.utime = utime;
    mocap.body = "drone";
    EXPECT_EQ(ValidateMocap(mocap, &detail), RejectCause::kWrongFormat) << utime;
    cv::Mat frame(96, 160, CV_8UC1, cv::Scalar(1));
    EXPECT_EQ(ValidateFrame(data::FrameMessage(frame, utime, 0), &detail), RejectCause::kWrongFormat) << utime;
  }
  nanotune_msgs::odometry_t odometry{};
  odometry.utime = kMaxMessageUtime;
  EXPECT_FALSE(ValidateOdometry(odometry, &detail));
}

TEST(Intake, CounterCountsByCause) {
  RejectCounter counter(/*log=*/false);
  counter.Count(RejectCause::kNotFinite, "C", "");
  counter.Count(RejectCause::kNotFinite, "C", "");
  counter.Count(RejectCause::kBadTag, "C", "");
  EXPECT_EQ(counter.count(RejectCause::kNotFinite), 2);
  EXPECT_EQ(counter.total(), 3);
  const auto nonzero = counter.NonZero();
  ASSERT_EQ(nonzero.size(), 2u);
  EXPECT_EQ(nonzero[0].first, "not_finite");
  EXPECT_EQ(nonzero[1].first, "bad_tag");
}

TEST(BoundedQueue, AFullQueueRefusesInsteadOfGrowing) {
  BoundedQueue<int> queue(2);
  EXPECT_TRUE(queue.TryPush(1));
  EXPECT_TRUE(queue.TryPush(2));
  EXPECT_FALSE(queue.TryPush(3));
  EXPECT_EQ(queue.Pop(std::chrono::milliseconds(0)), 1);
  EXPECT_TRUE(queue.TryPush(4));
  EXPECT_EQ(queue.Pop(std::chrono::milliseconds(0)), 2);
  EXPECT_EQ(queue.Pop(std::chrono::milliseconds(0)), 4);
  EXPECT_FALSE(queue.Pop(std::chrono::milliseconds(0)));
}

}  // namespace
}  // namespace nanotune::services
