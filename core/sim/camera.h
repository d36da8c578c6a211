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
#include <opencv2/core.hpp>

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

// A real lens in front of the sensor (the `sim2real` domain): the focal length
// against the pinhole's, the principal point's offset from the image centre, and
// Brown's radial distortion on normalised coordinates (OpenCV's k1, k2):
// a ray at normalised radius r lands at radius r (1 + k1 r^2 + k2 r^4)
// (k1 < 0: barrel, off-centre points move inward).
struct LensModel {
  double focal_scale = 1.0;
  double principal_dx_px = 0.0;  // +: the principal point is right of the centre
  double principal_dy_px = 0.0;  // +: below the centre
  double k1 = 0.0;
  double k2 = 0.0;

  bool IsPinhole() const;
};

// Pixel coordinates of a camera-frame point through `lens` on `camera`'s image,
// or nothing when it is not in front of the camera.
std::optional<Eigen::Vector2d> ProjectThroughLens(const PinholeCamera& camera, const LensModel& lens,
                                                  const Eigen::Vector3d& point_in_camera);

// Makes a lens image from a pinhole render: the scene is rendered by render_camera()
// (the lens's focal length, wider than the image so that it covers every ray the
// lens image sees), then Apply() resamples it (bilinear) at each lens pixel's ray.
// Throws std::invalid_argument when the distortion folds over inside the image
// (k1 too negative for its field of view) or the focal scale is not positive.
class LensWarp {
 public:
  LensWarp(const PinholeCamera& image_camera, const LensModel& lens);

  const PinholeCamera& render_camera() const { return render_camera_; }
  // `rendered` (CV_32F, render_camera()'s size) -> `image` (image_camera's size).
  void Apply(const cv::Mat& rendered, cv::Mat* image) const;

 private:
  PinholeCamera render_camera_;
  cv::Mat map_x_, map_y_;  // CV_32F, per lens pixel: where it samples the render
};

}  // namespace nanotune::sim
