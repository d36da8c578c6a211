#pragma once
// A flight: time-ordered samples at camera-frame times, as read from an LCM log
// (core/data/flight_log.h) or produced by the simulator (core/sim/).
//
// Frames and conventions (see README "Poses"):
//   world  W: gravity-aligned, z up (motion-capture frame).
//   drone  D: the drone's 4-DOF frame (x forward, y left, z up, yaw only).
//   subject H: centred on the subject's head, z up, x pointing out of the subject's
//              back, so phi = 0 when the subject faces the drone's camera.
//   odom   O: the frame of the drone's onboard odometry (drifts w.r.t. W).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/pose4.h"

namespace nanotune::data {

inline constexpr int kFrameWidth = 160;
inline constexpr int kFrameHeight = 96;
inline const cv::Size kFrameSize(kFrameWidth, kFrameHeight);  // as OpenCV takes it

struct Sample {
  int64_t utime = 0;                  // frame time, microseconds
  cv::Mat image;                      // CV_8UC1, kFrameHeight x kFrameWidth
  geometry::Pose4d odometry;          // drone pose D in O, from onboard odometry (noisy)
  std::optional<geometry::Pose4d> drone_truth;    // D in W, motion capture
  std::optional<geometry::Pose4d> subject_truth;  // H in W, motion capture
  // The regression label: H in D, drone_truth^-1 * subject_truth (present when both are).
  std::optional<geometry::Pose4d> label;
};

// The operator's statement that the subject holds still at `pose` (H in D, D at the
// drone's hover point: its mean odometry pose over the hold) from utime_begin to
// utime_end, both inclusive: the paper's
// cooperative scenario, labels where there is no motion capture
// (lcm_types/subject_hold_t.lcm; core/data/label_setup.h's HoldTargets).
struct SubjectHold {
  int64_t utime_begin = 0;
  int64_t utime_end = 0;
  geometry::Pose4d pose;
};

struct Flight {
  std::string name;
  std::vector<Sample> samples;  // strictly increasing utime
  std::vector<SubjectHold> holds;  // in order of utime_begin, not overlapping

  double duration_s() const {
    return samples.size() < 2 ? 0.0 : (samples.back().utime - samples.front().utime) * 1e-6;
  }
};

}  // namespace nanotune::data
