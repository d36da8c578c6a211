#include "core/sim/camera.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

namespace nanotune::sim {

double PinholeCamera::focal_px() const { return cx() / std::tan(0.5 * horizontal_fov_rad); }

double PinholeCamera::vertical_fov_rad() const { return 2.0 * std::atan(cy() / focal_px()); }

std::optional<Eigen::Vector2d> PinholeCamera::Project(const Eigen::Vector3d& p) const {
  if (p.x() <= 1e-3) return std::nullopt;
  const double f = focal_px();
  return Eigen::Vector2d(cx() - f * p.y() / p.x(), cy() - f * p.z() / p.x());
}

Eigen::Vector3d PinholeCamera::PixelRay(int col, int row) const {
  const double f = focal_px();
  return Eigen::Vector3d(1.0, -(col + 0.5 - cx()) / f, -(row + 0.5 - cy()) / f);
}

Eigen::Matrix3d CameraPose::WorldFromCamera() const {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

bool LensModel::IsPinhole() const {
  return focal_scale == 1.0 && principal_dx_px == 0.0 && principal_dy_px == 0.0 && k1 == 0.0 && k2 == 0.0;
}

namespace {

double DistortionFactor(const LensModel& lens, double r2) { return 1.0 + lens.k1 * r2 + lens.k2 * r2 * r2; }

// The undistorted normalised radius whose image is at `distorted` (Newton on
// r (1 + k1 r^2 + k2 r^4) = distorted, from r = distorted). OpenCV's undistortPoints
// does the same but lives in calib3d, which the simulator does not otherwise need.
double UndistortRadius(const LensModel& lens, double distorted) {
  double r = distorted;
  for (int i = 0; i < 50; ++i) {
    const double r2 = r * r;
    const double value = r * DistortionFactor(lens, r2) - distorted;
    const double slope = 1.0 + 3.0 * lens.k1 * r2 + 5.0 * lens.k2 * r2 * r2;
    if (!(slope > 1e-3)) {
      throw std::invalid_argument("lens distortion k1 " + std::to_string(lens.k1) + ", k2 " + std::to_string(lens.k2) +
                                  " folds over at normalised radius " + std::to_string(r) + " inside the image");
    }
    const double step = value / slope;
    r -= step;
    if (std::abs(step) < 1e-12) break;
  }
  return r;
}

}  // namespace

std::optional<Eigen::Vector2d> ProjectThroughLens(const PinholeCamera& camera, const LensModel& lens,
                                                  const Eigen::Vector3d& p) {
  if (p.x() <= 1e-3) return std::nullopt;
  const double a = -p.y() / p.x(), b = -p.z() / p.x();  // normalised image coordinates (u right, v down)
  const double factor = DistortionFactor(lens, a * a + b * b);
  const double f = camera.focal_px() * lens.focal_scale;
  return Eigen::Vector2d(camera.cx() + lens.principal_dx_px + f * a * factor,
                         camera.cy() + lens.principal_dy_px + f * b * factor);
}

LensWarp::LensWarp(const PinholeCamera& image_camera, const LensModel& lens) {
  if (!(lens.focal_scale > 0.0)) {
    throw std::invalid_argument("lens focal scale must be positive, got " + std::to_string(lens.focal_scale));
  }
  const double f = image_camera.focal_px() * lens.focal_scale;
  const double cx = image_camera.cx() + lens.principal_dx_px, cy = image_camera.cy() + lens.principal_dy_px;
  // Each lens pixel's undistorted normalised coordinates.
  cv::Mat a(image_camera.height, image_camera.width, CV_64F), b(a.size(), CV_64F);
  double reach_a = 0.0, reach_b = 0.0;
  for (int r = 0; r < image_camera.height; ++r) {
    for (int c = 0; c < image_camera.width; ++c) {
      const double da = (c + 0.5 - cx) / f, db = (r + 0.5 - cy) / f;
      const double distorted = std::hypot(da, db);
      const double scale = distorted > 0.0 ? UndistortRadius(lens, distorted) / distorted : 1.0;
      a.at<double>(r, c) = da * scale;
      b.at<double>(r, c) = db * scale;
      reach_a = std::max(reach_a, std::abs(da * scale));
      reach_b = std::max(reach_b, std::abs(db * scale));
    }
  }
  // A render wide enough for every ray, plus two pixels for the bilinear taps.
  const int half_width = static_cast<int>(std::ceil(reach_a * f)) + 2;
  const int half_height = static_cast<int>(std::ceil(reach_b * f)) + 2;
  render_camera_.width = 2 * half_width;
  render_camera_.height = 2 * half_height;
  render_camera_.horizontal_fov_rad = 2.0 * std::atan(half_width / f);
  map_x_.create(a.size(), CV_32F);
  map_y_.create(a.size(), CV_32F);
  for (int r = 0; r < a.rows; ++r) {
    for (int c = 0; c < a.cols; ++c) {
      // Pixel (col, row) of the render is centred at (col + 0.5, row + 0.5).
      map_x_.at<float>(r, c) = static_cast<float>(half_width + f * a.at<double>(r, c) - 0.5);
      map_y_.at<float>(r, c) = static_cast<float>(half_height + f * b.at<double>(r, c) - 0.5);
    }
  }
}

void LensWarp::Apply(const cv::Mat& rendered, cv::Mat* image) const {
  cv::remap(rendered, *image, map_x_, map_y_, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
}

}  // namespace nanotune::sim
