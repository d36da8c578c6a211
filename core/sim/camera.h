#pragma once
// The AI-deck camera (Himax HM01B0) as Frontnet sees it: a 160x96 gray-scale
// pinhole camera mounted at the front of the drone, looking forward, no tilt.
// See docs/simulator.md for the field of view chosen and why.
//
// Camera body frame = drone frame D: x forward (optical axis), y left, z up.
// Pixel coordinates: u to the right, v down; pixel (col, row) covers
// [col, col + 1) x [row, row + 1), so its centre is at (col + 0.5, row + 0.5).

#include <optional>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/data/flight.h"

namespace nanotune::sim {

struct PinholeCamera {
  int width = data::kFrameWidth;
  int height = data::kFrameHeight;
  // 90 degrees: the +-45 degree field of the authors' plots (docs/simulator.md).
  double horizontal_fov_rad = M_PI / 2.0;

  // Square pixels, principal point at the image centre.
  double focal_px() const;
  double cx() const { return 0.5 * width; }
  double cy() const { return 0.5 * height; }
  double vertical_fov_rad() const;

  // Pixel coordinates of a point in the camera body frame, or nothing when the
  // point is not in front of the camera (x <= 1 mm).
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& point_in_camera) const;
  // The (unnormalised, x = 1) direction of the ray through a pixel's centre.
  Eigen::Vector3d PixelRay(int col, int row) const;
};

// Where the camera is and how it is turned: R = Rz(yaw) * Ry(pitch) * Rx(roll),
// world-from-camera. pitch > 0 is nose down (the drone accelerating forward).
struct CameraPose {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double yaw = 0.0;
  double pitch = 0.0;
  double roll = 0.0;

  Eigen::Matrix3d WorldFromCamera() const;
};

}  // namespace nanotune::sim
