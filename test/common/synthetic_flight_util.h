#pragma once
// A small synthetic flight for the fine-tuning tests: the drone circles a subject
// who alternates between walking and standing still; each frame shows a bright disc
// where a pinhole camera would see the subject's head. Not the simulator: just
// enough structure for items, pairs and still runs to be checked.

#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/data/flight.h"

namespace nanotune::train {

// The frame indices begin, begin + 1, ..., end - 1: a segment or a held-back set.
inline std::vector<int> FrameRange(int begin, int end) {
  std::vector<int> indices;
  for (int i = begin; i < end; ++i) indices.push_back(i);
  return indices;
}

inline data::Flight SyntheticFlight(int frames, double rate_hz = 4.0) {
  data::Flight flight;
  flight.name = "synthetic";
  for (int k = 0; k < frames; ++k) {
    const double t = k / rate_hz;
    // Subject: walks along x for 5 s, stands still for 5 s, and so on.
    const double cycle = std::fmod(t, 10.0);
    const double walked = std::floor(t / 10.0) * 5.0 + std::min(cycle, 5.0);
    const geometry::Pose4d subject{0.4 * walked, 0.0, 1.6, 0.3 * std::floor(t / 10.0)};
    // Drone: 1.5 m in front of the subject on a slowly turning bearing, facing it.
    const double bearing = 0.05 * t;
    const geometry::Pose4d drone{subject.x + 1.5 * std::cos(bearing), subject.y + 1.5 * std::sin(bearing), 1.4,
                                 geometry::WrapAngle(bearing + M_PI)};
    data::Sample s;
    s.utime = 1'000'000 + static_cast<int64_t>(std::llround(t * 1e6));
    s.drone_truth = drone;
    s.subject_truth = subject;
    s.label = drone.Between(subject);
    s.odometry = {drone.x + 0.01 * t, drone.y - 0.005 * t, drone.z, drone.phi + 0.001 * t};  // slow drift
    s.image = cv::Mat(data::kFrameHeight, data::kFrameWidth, CV_8UC1, cv::Scalar(40));
    const double f = 80.0;  // focal length in pixels
    const auto& l = *s.label;
    const int u = static_cast<int>(80 - f * l.y / l.x), v = static_cast<int>(48 - f * l.z / l.x);
    cv::circle(s.image, {u, v}, static_cast<int>(30 / l.x), cv::Scalar(220), cv::FILLED);
    flight.samples.push_back(std::move(s));
  }
  return flight;
}

}  // namespace nanotune::train
