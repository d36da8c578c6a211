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
  // The SE(3) matrix [Rz(phi) t; 0 1] of Trans(x, y, z) * Rz(phi).
  Eigen::Matrix<T, 4, 4> ToMatrix() const {
    using std::cos;
    using std::sin;
    const T c = cos(phi);
    const T s = sin(phi);
    Eigen::Matrix<T, 4, 4> m;
    m << c, -s, T(0), x,  //
        s, c, T(0), y,    //
        T(0), T(0), T(1), z, T(0), T(0), T(0), T(1);
    return m;
  }
  // Projects an SE(3) matrix onto 4 DOF: keeps the translation and the yaw of the
  // rotation's x axis (exact for matrices built as Trans * Rz; roll and pitch, if
  // any, are dropped rather than rejected because odometry matrices carry small tilts).
  static Pose4 FromMatrix(const Eigen::Matrix<T, 4, 4>& m) {
    using std::atan2;
    return Pose4{m(0, 3), m(1, 3), m(2, 3), atan2(m(1, 0), m(0, 0))};
  }
  template <typename U>
  Pose4<U> Cast() const {
    return Pose4<U>{U(x), U(y), U(z), U(phi)};
  }
};

using Pose4d = Pose4<double>;

}  // namespace nanotune::geometry
