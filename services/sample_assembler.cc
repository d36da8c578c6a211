#include "services/sample_assembler.h"

namespace nanotune::services {
namespace {
constexpr int64_t kMatchWindowUs = 50'000;  // as ReadFlightLog
constexpr size_t kHistory = 256;            // events kept per stream (> 50 ms at any sane rate)
}  // namespace

std::optional<geometry::Pose4d> SampleAssembler::Match(const std::deque<Timed>& events, int64_t utime) {
  for (auto it = events.rbegin(); it != events.rend(); ++it) {
    if (it->utime > utime) continue;
    if (utime - it->utime <= kMatchWindowUs) return it->pose;
    break;
  }
  return std::nullopt;
}

void SampleAssembler::Keep(std::deque<Timed>& events, int64_t utime, const geometry::Pose4d& pose) {
  events.push_back({utime, pose});
  while (events.size() > kHistory) events.pop_front();
}

void SampleAssembler::CompleteLocked() {
  if (!pending_) return;
  data::Sample sample = std::move(*pending_);
  pending_.reset();
  const std::optional<geometry::Pose4d> odometry = Match(odometry_, sample.utime);
  if (!odometry) {
    if (on_no_odometry_) on_no_odometry_(sample.utime);
    return;
  }
  sample.odometry = *odometry;
  sample.drone_truth = Match(drone_, sample.utime);
  sample.subject_truth = Match(subject_, sample.utime);
  if (sample.drone_truth && sample.subject_truth) sample.label = sample.drone_truth->Between(*sample.subject_truth);
  on_sample_(sample);
}

void SampleAssembler::AddFrame(int64_t utime, cv::Mat image) {
  std::lock_guard lock(mutex_);
  CompleteLocked();
  data::Sample sample;
  sample.utime = utime;
  sample.image = std::move(image);
  pending_ = std::move(sample);
}

void SampleAssembler::AddOdometry(int64_t utime, const geometry::Pose4d& pose) {
  std::lock_guard lock(mutex_);
  Keep(odometry_, utime, pose);
}
void SampleAssembler::AddDroneMocap(int64_t utime, const geometry::Pose4d& pose) {
  std::lock_guard lock(mutex_);
  Keep(drone_, utime, pose);
}
void SampleAssembler::AddSubjectMocap(int64_t utime, const geometry::Pose4d& pose) {
  std::lock_guard lock(mutex_);
  Keep(subject_, utime, pose);
}
void SampleAssembler::Flush() {
  std::lock_guard lock(mutex_);
  CompleteLocked();
}

}  // namespace nanotune::services
