#include "core/sim/camera.h"

#include <cmath>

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

}  // namespace nanotune::sim
