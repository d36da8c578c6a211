#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "core/geometry/pose4.h"

namespace nanotune::geometry {
namespace {

// Largest element difference, by a plain loop: GCC 12 warns (falsely, inside its own
// AVX-512 intrinsics) on Eigen's vectorised 4x4 reductions under -march=native.
double MaxDifference(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  double worst = 0.0;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) worst = std::max(worst, std::abs(a(r, c) - b(r, c)));
  }
  return worst;
}

TEST(Pose4MatrixTest, ToMatrixIsTranslationTimesYaw) {
  const Pose4d p{1.0, -2.0, 0.5, 0.7};
  const Eigen::Affine3d expected =
      Eigen::Translation3d(1.0, -2.0, 0.5) * Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ());
  EXPECT_LT(MaxDifference(p.ToMatrix(), expected.matrix()), 1e-14);
}

TEST(Pose4MatrixTest, FromMatrixInvertsToMatrix) {
  const Pose4d p{-0.3, 2.2, 1.1, -2.9};
  const Pose4d q = Pose4d::FromMatrix(p.ToMatrix());
  EXPECT_NEAR(q.x, p.x, 1e-14);
  EXPECT_NEAR(q.y, p.y, 1e-14);
  EXPECT_NEAR(q.z, p.z, 1e-14);
  EXPECT_NEAR(q.phi, p.phi, 1e-14);
}

TEST(Pose4MatrixTest, ComposeAndInverseAgreeWithMatrices) {
  const Pose4d a{1.0, 0.5, 0.2, 2.5}, b{-0.4, 1.5, -0.1, 1.9};
  EXPECT_LT(MaxDifference(a.Compose(b).ToMatrix(), a.ToMatrix() * b.ToMatrix()), 1e-12);
  EXPECT_LT(MaxDifference(a.Inverse().ToMatrix(), a.ToMatrix().inverse()), 1e-12);
  EXPECT_LT(MaxDifference(a.Between(b).ToMatrix(), a.ToMatrix().inverse() * b.ToMatrix()), 1e-12);
}

}  // namespace
}  // namespace nanotune::geometry
