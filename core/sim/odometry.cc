#include "core/sim/odometry.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "core/sim/random.h"

namespace nanotune::sim {

double ZNoiseSigma(const OdometryNoise& noise, double altitude) {
  return noise.z_sigma_base + noise.z_sigma_at_4m * std::pow(altitude / 4.0, 8);
}

void ApplyOdometryNoise(data::Flight* flight, const OdometryNoise& noise, uint64_t seed) {
  if (noise.xy_random_walk < 0 || noise.yaw_random_walk < 0 || noise.z_sigma_base < 0 || noise.z_sigma_at_4m < 0) {
    throw std::invalid_argument("odometry noise parameters must be non-negative");
  }
  if (!(std::abs(noise.flow_scale_error) < 1.0)) {
    throw std::invalid_argument("the flow scale error must be in (-1, 1), got " + std::to_string(noise.flow_scale_error));
  }
  const bool systematic = noise.flow_scale_error != 0.0 || noise.yaw_bias_rad_s != 0.0;
  Rng rng(seed);
  double error_x = 0.0, error_y = 0.0, error_yaw = 0.0;
  for (size_t i = 0; i < flight->samples.size(); ++i) {
    data::Sample& sample = flight->samples[i];
    if (!sample.drone_truth) {
      throw std::invalid_argument("flight '" + flight->name + "': sample " + std::to_string(i) + " at utime " +
                                  std::to_string(sample.utime) + " has no drone_truth for odometry");
    }
    if (i > 0) {
      const double dt = (sample.utime - flight->samples[i - 1].utime) * 1e-6;
      const double root_dt = std::sqrt(std::max(dt, 0.0));
      error_x += noise.xy_random_walk * root_dt * rng.Normal();
      error_y += noise.xy_random_walk * root_dt * rng.Normal();
      error_yaw += noise.yaw_random_walk * root_dt * rng.Normal();
      if (systematic) {
        // Dead reckoning integrates the flow's velocity: a scale error accumulates
        // along the path, and a gyro bias along the time.
        const geometry::Pose4d& previous = *flight->samples[i - 1].drone_truth;
        error_x += noise.flow_scale_error * (sample.drone_truth->x - previous.x);
        error_y += noise.flow_scale_error * (sample.drone_truth->y - previous.y);
        error_yaw += noise.yaw_bias_rad_s * dt;
      }
    }
    const geometry::Pose4d& truth = *sample.drone_truth;
    const double z_sigma = ZNoiseSigma(noise, truth.z);
    sample.odometry = geometry::Pose4d{truth.x + error_x, truth.y + error_y, truth.z + z_sigma * rng.Normal(),
                                       geometry::WrapAngle(truth.phi + error_yaw)};
  }
}

}  // namespace nanotune::sim
