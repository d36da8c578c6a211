#pragma once
// The LCM messages of a flight (lcm_types/nanotune_msgs) and the values they
// carry. The flight log and the daemon both read and write these messages; the
// field mapping, the frame format and the physical bounds of a pose live here
// once so that a log and a live stream are read the same way.

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nanotune_msgs/image_t.hpp>
#include <nanotune_msgs/mocap_pose_t.hpp>
#include <nanotune_msgs/odometry_t.hpp>
#include <nanotune_msgs/subject_hold_t.hpp>
#include <opencv2/core.hpp>

#include "core/data/flight.h"
#include "core/geometry/pose4.h"

namespace nanotune::data {

// Physical bounds of a pose: a nano-drone and its subject are within a kilometre of
// the origin; an unwrapped yaw of 10^4 rad is ~1600 turns. Anything beyond is a
// corrupt value (x = 1e300 would otherwise become a 300-digit MAE).
inline constexpr double kMaxAbsPosition = 1000.0;
inline constexpr double kMaxAbsYaw = 10000.0;

// Why `pose` cannot be a measured pose (NaN or infinity, or outside the bounds
// above), or nullopt when it can.
std::optional<std::string> PoseProblem(const geometry::Pose4d& pose);

// A 160x96 GRAY8 image_t of `frame` (CV_8UC1, kFrameHeight x kFrameWidth).
nanotune_msgs::image_t FrameMessage(const cv::Mat& frame, int64_t utime, int64_t seq);
// Why `message` cannot be a network input (pixel format, size, stride, or a data
// array shorter than its size field), or nullopt when it can.
std::optional<std::string> FrameMessageProblem(const nanotune_msgs::image_t& message);
// The 96x160 CV_8UC1 frame of a message without a FrameMessageProblem (rows copied
// out of a possibly padded stride).
cv::Mat FrameImage(const nanotune_msgs::image_t& message);

// The drone's pose in its odometry frame, with its rate of change (x, y, z per s,
// phi: yaw rate); rates are zero when unknown.
nanotune_msgs::odometry_t OdometryMessage(int64_t utime, const geometry::Pose4d& pose,
                                          const geometry::Pose4d& rate = {});
// A motion-capture body's pose (roll and pitch zero: poses are 4-DOF).
nanotune_msgs::mocap_pose_t MocapMessage(int64_t utime, const std::string& body, const geometry::Pose4d& pose);

// The operator's hold statement, logged at `utime`.
nanotune_msgs::subject_hold_t HoldMessage(int64_t utime, const SubjectHold& hold);
// Why `hold` cannot be a statement (an end before its begin, a non-finite pose or one
// beyond the bounds above, a subject more than kMaxHoldDistance from the drone), or
// nullopt when it can.
std::optional<std::string> HoldProblem(const SubjectHold& hold);
inline constexpr double kMaxHoldDistance = 10.0;  // m: the drone sees a person no farther
SubjectHold HoldFromMessage(const nanotune_msgs::subject_hold_t& message);

// The 4-DOF poses the messages carry, yaw as sent (not wrapped).
geometry::Pose4d OdometryPose(const nanotune_msgs::odometry_t& message);
geometry::Pose4d MocapPose(const nanotune_msgs::mocap_pose_t& message);

// Any LCM message as its bytes on the wire.
template <typename Message>
std::vector<uint8_t> EncodeMessage(const Message& message) {
  std::vector<uint8_t> bytes(message.getEncodedSize());
  const int written = message.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  if (written != static_cast<int>(bytes.size())) {
    throw std::runtime_error("LCM encoding of " + std::string(Message::getTypeName()) + " failed");
  }
  return bytes;
}

}  // namespace nanotune::data
