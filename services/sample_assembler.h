#pragma once
// Turns the live streams (frames, odometry, optional motion capture) into the
// data::Sample of each frame, with the same matching rule ReadFlightLog applies to a
// log: odometry and motion capture at the frame's exact utime, else the latest event
// at most 50 ms before it. Events of one utime arrive one after the other (a log
// writes the frame first), so a frame is completed when the next frame arrives, or
// by Flush(); a frame without odometry is reported to `on_no_odometry`.

#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>

#include "core/data/flight.h"

namespace nanotune::services {

class SampleAssembler {
 public:
  using SampleCallback = std::function<void(const data::Sample&)>;
  SampleAssembler(SampleCallback on_sample, std::function<void(int64_t utime)> on_no_odometry)
      : on_sample_(std::move(on_sample)), on_no_odometry_(std::move(on_no_odometry)) {}

  void AddFrame(int64_t utime, cv::Mat image);
  void AddOdometry(int64_t utime, const geometry::Pose4d& pose);
  void AddDroneMocap(int64_t utime, const geometry::Pose4d& pose);
  void AddSubjectMocap(int64_t utime, const geometry::Pose4d& pose);
  // Completes the pending frame now.
  void Flush();

 private:
  struct Timed {
    int64_t utime;
    geometry::Pose4d pose;
  };
  static std::optional<geometry::Pose4d> Match(const std::deque<Timed>& events, int64_t utime);
  static void Keep(std::deque<Timed>& events, int64_t utime, const geometry::Pose4d& pose);
  void CompleteLocked();

  SampleCallback on_sample_;
  std::function<void(int64_t)> on_no_odometry_;
  std::mutex mutex_;
  std::optional<data::Sample> pending_;
  std::deque<Timed> odometry_, drone_, subject_;
};

}  // namespace nanotune::services
