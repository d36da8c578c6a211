#pragma once
// 4-DOF poses T = Trans(x, y, z) * Rz(phi), templated on the scalar so that Ceres
// Jets flow through them. Angles are radians; phi is kept wrapped to (-pi, pi].

#include <cmath>

#include <Eigen/Core>

namespace nanotune::geometry {

// Wraps an angle to (-pi, pi]. Works for double and ceres::Jet.
template <typename T>
T WrapAngle(const T& angle) {
  using std::atan2;
  using std::cos;
  using std::sin;
  return atan2(sin(angle), cos(angle));
}

template <typename T>
struct Pose4 {
  T x{0};
  T y{0};
  T z{0};
  T phi{0};

  static Pose4 Identity() { return Pose4{T(0), T(0), T(0), T(0)}; }

  // this * other: other's frame expressed in this pose's parent frame.
  Pose4 Compose(const Pose4& other) const {
    using std::cos;
    using std::sin;
    const T c = cos(phi);
    const T s = sin(phi);
    return Pose4{x + c * other.x - s * other.y, y + s * other.x + c * other.y, z + other.z,
                 WrapAngle(phi + other.phi)};
  }

  Pose4 Inverse() const {
    using std::cos;
    using std::sin;
    const T c = cos(phi);
    const T s = sin(phi);
    return Pose4{-(c * x + s * y), -(-s * x + c * y), -z, WrapAngle(-phi)};
  }

  // this^-1 * other: the pose of `other` seen from this one.
  Pose4 Between(const Pose4& other) const { return Inverse().Compose(other); }

  Eigen::Matrix<T, 4, 1> Vector() const { return {x, y, z, phi}; }
  static Pose4 FromVector(const Eigen::Matrix<T, 4, 1>& v) { return Pose4{v[0], v[1], v[2], v[3]}; }
  template <typename U>
  Pose4<U> Cast() const {
    return Pose4<U>{U(x), U(y), U(z), U(phi)};
  }
};

using Pose4d = Pose4<double>;

}  // namespace nanotune::geometry
