#pragma once
// Health: the state-consistency residual (eq. 3, core/geometry/state_consistency.h)
// of the daemon's own predictions against the drone's odometry, over sliding pairs
// of frames about dt apart while the subject is still. A model that fits its domain
// predicts poses that move with the drone's odometry; after a domain shift its
// predictions stop doing so and the residual rises. Above `threshold` (with at
// least `min_pairs` pairs in the window) the alarm is raised.
//
// Still: when subject motion capture is present, the subject's speed (finite
// differences) stays <= 0.1 m/s over the pair; without it the subject is assumed
// still (as the sc-unknown label setups do), and status says so.

#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>

#include "core/data/flight.h"

namespace nanotune::services {

struct HealthOptions {
  double dt_s = 1.0;        // pair spacing
  int window_pairs = 64;    // residual = mean over the last this many pairs
  int min_pairs = 16;       // no alarm before this many
  double threshold = 0.3;   // mean L1 residual (per output, m or rad) that raises the alarm
  // Frames remembered at most (the oldest go first): the time span alone does not bound
  // them, since frames may come any number per second.
  size_t max_frames = 2048;
};

struct HealthReading {
  double residual = -1.0;  // -1: no pair yet
  int pairs = 0;
  bool alarm = false;
  bool subject_assumed_still = true;  // no subject mocap seen in the window
};

class HealthMonitor {
 public:
  explicit HealthMonitor(HealthOptions options) : options_(options) {}

  // The model's prediction for the frame at `utime` (inference thread) and the
  // frame's sample (odometry, optional mocap; image unused). Either may come first.
  void AddPrediction(int64_t utime, const geometry::Pose4d& prediction);
  void AddSample(const data::Sample& sample);
  // Forgets the window (after a model swap: the new model's residual starts afresh).
  void Reset();

  HealthReading Reading() const;
  size_t remembered_frames() const;
  const HealthOptions& options() const { return options_; }

 private:
  struct Frame {
    std::optional<geometry::Pose4d> prediction;
    std::optional<geometry::Pose4d> odometry;
    std::optional<geometry::Pose4d> subject;
    bool has_sample = false;
    bool used = false;
  };
  void TryPairLocked(int64_t utime_j);

  HealthOptions options_;
  mutable std::mutex mutex_;
  std::map<int64_t, Frame> frames_;  // by utime, the last few seconds
  std::deque<double> residuals_;
  std::deque<bool> assumed_;
};

}  // namespace nanotune::services
