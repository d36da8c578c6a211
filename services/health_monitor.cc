#include "services/health_monitor.h"

#include <algorithm>
#include <cmath>

#include "core/geometry/state_consistency.h"

namespace nanotune::services {

void HealthMonitor::AddPrediction(int64_t utime, const geometry::Pose4d& prediction) {
  std::lock_guard lock(mutex_);
  frames_[utime].prediction = prediction;
  TryPairLocked(utime);
}

void HealthMonitor::AddSample(const data::Sample& sample) {
  std::lock_guard lock(mutex_);
  Frame& frame = frames_[sample.utime];
  frame.odometry = sample.odometry;
  frame.subject = sample.subject_truth;
  frame.has_sample = true;
  TryPairLocked(sample.utime);
}

void HealthMonitor::TryPairLocked(int64_t utime_j) {
  const int64_t dt_us = static_cast<int64_t>(options_.dt_s * 1e6);
  // Forget frames older than two pair spacings.
  while (!frames_.empty() && frames_.begin()->first < utime_j - 2 * dt_us - 1'000'000) frames_.erase(frames_.begin());
  while (frames_.size() > std::max<size_t>(options_.max_frames, 2)) {
    // The oldest, unless that is this frame (a frame older than all others): then the next.
    frames_.erase(frames_.begin()->first == utime_j ? std::next(frames_.begin()) : frames_.begin());
  }
  auto j = frames_.find(utime_j);
  if (j == frames_.end() || j->second.used || !j->second.prediction || !j->second.has_sample) return;
  // The frame nearest to t_j - dt, within a quarter of dt.
  auto i = frames_.lower_bound(utime_j - dt_us);
  auto best = frames_.end();
  for (auto candidate : {i, i == frames_.begin() ? frames_.end() : std::prev(i)}) {
    if (candidate == frames_.end() || candidate->first >= utime_j) continue;
    if (best == frames_.end() ||
        std::llabs(candidate->first - (utime_j - dt_us)) < std::llabs(best->first - (utime_j - dt_us))) {
      best = candidate;
    }
  }
  if (best == frames_.end() || std::llabs(best->first - (utime_j - dt_us)) > dt_us / 4) return;
  const Frame& fi = best->second;
  if (!fi.prediction || !fi.has_sample) return;
  j->second.used = true;
  bool assumed = true;
  if (fi.subject && j->second.subject) {
    assumed = false;
    // Still over the pair: every frame between i and j moves the subject slowly.
    std::optional<std::pair<int64_t, geometry::Pose4d>> previous;
    for (auto it = best; it != std::next(j); ++it) {
      if (!it->second.subject) continue;
      if (previous) {
        const double dt = (it->first - previous->first) * 1e-6;
        const auto& a = previous->second;
        const auto& b = *it->second.subject;
        const double d = std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) + (a.z - b.z) * (a.z - b.z));
        if (dt > 0 && d / dt > 0.1) return;  // the subject moved: not a usable pair
      }
      previous = std::make_pair(it->first, *it->second.subject);
    }
  }
  const geometry::Pose4d odometry_ij = geometry::RelativeMotion(*fi.odometry, *j->second.odometry);
  const geometry::PairConsistency c =
      geometry::EvaluateStateConsistency(*fi.prediction, *j->second.prediction, odometry_ij);
  const double residual = c.l1 / 4.0;  // mean over the four outputs, as the losses
  if (!std::isfinite(residual)) return;
  residuals_.push_back(residual);
  assumed_.push_back(assumed);
  while (static_cast<int>(residuals_.size()) > options_.window_pairs) {
    residuals_.pop_front();
    assumed_.pop_front();
  }
}

void HealthMonitor::Reset() {
  std::lock_guard lock(mutex_);
  frames_.clear();
  residuals_.clear();
  assumed_.clear();
}

size_t HealthMonitor::remembered_frames() const {
  std::lock_guard lock(mutex_);
  return frames_.size();
}

HealthReading HealthMonitor::Reading() const {
  std::lock_guard lock(mutex_);
  HealthReading reading;
  reading.pairs = static_cast<int>(residuals_.size());
  if (reading.pairs > 0) {
    double sum = 0.0;
    for (double r : residuals_) sum += r;
    reading.residual = sum / reading.pairs;
  }
  reading.subject_assumed_still = false;
  for (bool a : assumed_) reading.subject_assumed_still = reading.subject_assumed_still || a;
  reading.alarm = reading.pairs >= options_.min_pairs && reading.residual > options_.threshold;
  return reading;
}

}  // namespace nanotune::services
