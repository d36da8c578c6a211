#include "core/data/lcm_messages.h"

#include <cmath>
#include <cstdio>
#include <cstring>

#include "core/data/flight.h"

namespace nanotune::data {

std::optional<std::string> PoseProblem(const geometry::Pose4d& pose) {
  if (!std::isfinite(pose.x) || !std::isfinite(pose.y) || !std::isfinite(pose.z) || !std::isfinite(pose.phi)) {
    return std::string("it contains NaN or infinity");
  }
  if (std::abs(pose.x) > kMaxAbsPosition || std::abs(pose.y) > kMaxAbsPosition ||
      std::abs(pose.z) > kMaxAbsPosition || std::abs(pose.phi) > kMaxAbsYaw) {
    char text[160];
    std::snprintf(text, sizeof text,
                  "(%.6g m, %.6g m, %.6g m, %.6g rad) is outside the physical bounds |x|, |y|, |z| <= %.0f m, "
                  "|yaw| <= %.0f rad",
                  pose.x, pose.y, pose.z, pose.phi, kMaxAbsPosition, kMaxAbsYaw);
    return std::string(text);
  }
  return std::nullopt;
}

nanotune_msgs::image_t FrameMessage(const cv::Mat& frame, int64_t utime, int64_t seq) {
  nanotune_msgs::image_t message{};
  message.utime = utime;
  message.seq = seq;
  message.width = frame.cols;
  message.height = frame.rows;
  message.pixel_format = nanotune_msgs::image_t::GRAY8;
  message.stride = frame.cols;
  message.size = frame.cols * frame.rows;
  message.data.resize(message.size);
  for (int row = 0; row < frame.rows; ++row) {
    std::memcpy(message.data.data() + static_cast<size_t>(row) * message.stride, frame.ptr<uint8_t>(row),
                frame.cols);
  }
  return message;
}

std::optional<std::string> FrameMessageProblem(const nanotune_msgs::image_t& message) {
  if (message.pixel_format != nanotune_msgs::image_t::GRAY8) {
    return "pixel format " + std::to_string(message.pixel_format) + " is not GRAY8 (" +
           std::to_string(nanotune_msgs::image_t::GRAY8) + ")";
  }
  if (message.width != kFrameWidth || message.height != kFrameHeight) {
    return "size " + std::to_string(message.width) + "x" + std::to_string(message.height) + " is not " +
           std::to_string(kFrameWidth) + "x" + std::to_string(kFrameHeight);
  }
  if (message.stride < message.width ||
      static_cast<int64_t>(message.size) != static_cast<int64_t>(message.stride) * message.height ||
      static_cast<int64_t>(message.data.size()) != static_cast<int64_t>(message.size)) {
    return "stride " + std::to_string(message.stride) + " and size " + std::to_string(message.size) +
           " do not fit the frame (" + std::to_string(message.data.size()) + " data bytes)";
  }
  return std::nullopt;
}

cv::Mat FrameImage(const nanotune_msgs::image_t& message) {
  cv::Mat image(kFrameHeight, kFrameWidth, CV_8UC1);
  for (int row = 0; row < kFrameHeight; ++row) {
    std::memcpy(image.ptr<uint8_t>(row), message.data.data() + static_cast<size_t>(row) * message.stride,
                kFrameWidth);
  }
  return image;
}

nanotune_msgs::odometry_t OdometryMessage(int64_t utime, const geometry::Pose4d& pose,
                                          const geometry::Pose4d& rate) {
  nanotune_msgs::odometry_t message{};
  message.utime = utime;
  message.x = pose.x;
  message.y = pose.y;
  message.z = pose.z;
  message.yaw = pose.phi;
  message.vx = rate.x;
  message.vy = rate.y;
  message.vz = rate.z;
  message.yaw_rate = rate.phi;
  return message;
}

nanotune_msgs::mocap_pose_t MocapMessage(int64_t utime, const std::string& body, const geometry::Pose4d& pose) {
  nanotune_msgs::mocap_pose_t message{};
  message.utime = utime;
  message.body = body;
  message.x = pose.x;
  message.y = pose.y;
  message.z = pose.z;
  message.roll = 0.0;
  message.pitch = 0.0;
  message.yaw = pose.phi;
  return message;
}

nanotune_msgs::subject_hold_t HoldMessage(int64_t utime, const SubjectHold& hold) {
  nanotune_msgs::subject_hold_t message{};
  message.utime = utime;
  message.utime_begin = hold.utime_begin;
  message.utime_end = hold.utime_end;
  message.x = hold.pose.x;
  message.y = hold.pose.y;
  message.z = hold.pose.z;
  message.phi = hold.pose.phi;
  return message;
}

std::optional<std::string> HoldProblem(const SubjectHold& hold) {
  if (hold.utime_end < hold.utime_begin) {
    return "it ends (utime " + std::to_string(hold.utime_end) + ") before it begins (utime " +
           std::to_string(hold.utime_begin) + ")";
  }
  if (auto problem = PoseProblem(hold.pose)) return problem;
  const double distance = std::sqrt(hold.pose.x * hold.pose.x + hold.pose.y * hold.pose.y + hold.pose.z * hold.pose.z);
  if (distance > kMaxHoldDistance) {
    return "the subject is stated " + std::to_string(distance) + " m from the drone, beyond " +
           std::to_string(kMaxHoldDistance) + " m";
  }
  return std::nullopt;
}

SubjectHold HoldFromMessage(const nanotune_msgs::subject_hold_t& message) {
  return {message.utime_begin, message.utime_end, {message.x, message.y, message.z, message.phi}};
}

geometry::Pose4d OdometryPose(const nanotune_msgs::odometry_t& message) {
  return {message.x, message.y, message.z, message.yaw};
}

geometry::Pose4d MocapPose(const nanotune_msgs::mocap_pose_t& message) {
  return {message.x, message.y, message.z, message.yaw};
}

}  // namespace nanotune::data
