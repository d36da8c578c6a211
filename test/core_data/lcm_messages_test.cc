// The message <-> value mapping shared by the flight log and the daemon.
#include "core/data/lcm_messages.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/data/flight.h"

namespace nanotune::data {
namespace {

cv::Mat Ramp() {
  cv::Mat frame(kFrameHeight, kFrameWidth, CV_8UC1);
  for (int r = 0; r < frame.rows; ++r) {
    for (int c = 0; c < frame.cols; ++c) frame.at<uint8_t>(r, c) = static_cast<uint8_t>(r * 7 + c);
  }
  return frame;
}

TEST(LcmMessagesTest, FrameRoundTripsThroughItsMessageAndItsBytes) {
  const cv::Mat frame = Ramp();
  const nanotune_msgs::image_t message = FrameMessage(frame, 1234, 5);
  EXPECT_EQ(message.utime, 1234);
  EXPECT_EQ(message.seq, 5);
  ASSERT_FALSE(FrameMessageProblem(message).has_value());
  const std::vector<uint8_t> bytes = EncodeMessage(message);
  nanotune_msgs::image_t decoded;
  ASSERT_EQ(decoded.decode(bytes.data(), 0, static_cast<int>(bytes.size())), static_cast<int>(bytes.size()));
  EXPECT_EQ(cv::norm(FrameImage(decoded), frame, cv::NORM_INF), 0.0);
}

TEST(LcmMessagesTest, APaddedStrideIsReadRowByRow) {
  const cv::Mat frame = Ramp();
  nanotune_msgs::image_t message = FrameMessage(frame, 1, 0);
  const int stride = kFrameWidth + 3;
  message.stride = stride;
  message.size = stride * kFrameHeight;
  message.data.assign(message.size, 0xEE);
  for (int r = 0; r < kFrameHeight; ++r) {
    std::copy(frame.ptr<uint8_t>(r), frame.ptr<uint8_t>(r) + kFrameWidth, message.data.begin() + r * stride);
  }
  ASSERT_FALSE(FrameMessageProblem(message).has_value());
  EXPECT_EQ(cv::norm(FrameImage(message), frame, cv::NORM_INF), 0.0);
}

TEST(LcmMessagesTest, FramesThatAreNotNetworkInputsNameTheirProblem) {
  nanotune_msgs::image_t wrong_size = FrameMessage(cv::Mat(48, 80, CV_8UC1, cv::Scalar(1)), 1, 0);
  ASSERT_TRUE(FrameMessageProblem(wrong_size).has_value());
  EXPECT_NE(FrameMessageProblem(wrong_size)->find("80x48 is not 160x96"), std::string::npos);

  nanotune_msgs::image_t wrong_format = FrameMessage(Ramp(), 1, 0);
  wrong_format.pixel_format = nanotune_msgs::image_t::GRAY8 + 1;
  EXPECT_NE(FrameMessageProblem(wrong_format)->find("is not GRAY8"), std::string::npos);

  nanotune_msgs::image_t short_data = FrameMessage(Ramp(), 1, 0);
  short_data.stride = kFrameWidth - 1;
  EXPECT_NE(FrameMessageProblem(short_data)->find("do not fit the frame"), std::string::npos);
  nanotune_msgs::image_t lying_size = FrameMessage(Ramp(), 1, 0);
  lying_size.data.pop_back();
  EXPECT_TRUE(FrameMessageProblem(lying_size).has_value());
}

TEST(LcmMessagesTest, PosesCarryTheirFieldsAndRates) {
  const geometry::Pose4d pose{1.5, -0.25, 1.2, 3.5};  // yaw beyond pi is sent as is
  const nanotune_msgs::odometry_t odometry = OdometryMessage(10, pose, {0.1, 0.2, 0.3, 0.4});
  EXPECT_EQ(odometry.vx, 0.1);
  EXPECT_EQ(odometry.yaw_rate, 0.4);
  const geometry::Pose4d back = OdometryPose(odometry);
  EXPECT_EQ(back.x, pose.x);
  EXPECT_EQ(back.phi, pose.phi);
  EXPECT_EQ(OdometryMessage(10, pose).vz, 0.0);
  const nanotune_msgs::mocap_pose_t mocap = MocapMessage(10, "subject", pose);
  EXPECT_EQ(mocap.body, "subject");
  EXPECT_EQ(mocap.roll, 0.0);
  EXPECT_EQ(MocapPose(mocap).y, pose.y);
}

TEST(LcmMessagesTest, PoseProblemRejectsNonFiniteAndUnphysicalPoses) {
  EXPECT_FALSE(PoseProblem({999.0, -999.0, 2.0, 9999.0}).has_value());
  EXPECT_NE(PoseProblem({std::nan(""), 0, 0, 0})->find("NaN or infinity"), std::string::npos);
  EXPECT_NE(PoseProblem({0, 0, std::numeric_limits<double>::infinity(), 0})->find("NaN or infinity"),
            std::string::npos);
  const std::optional<std::string> far = PoseProblem({1e300, 0, 0, 0});
  ASSERT_TRUE(far.has_value());
  EXPECT_NE(far->find("outside the physical bounds"), std::string::npos);
  EXPECT_LT(far->size(), 200u);  // not a 300-digit number
  EXPECT_TRUE(PoseProblem({0, 0, 0, 1e5}).has_value());
}

}  // namespace
}  // namespace nanotune::data
