// Heading you can see: a person's front and back differ (face, nose, the shirt's
// front, hair at the back), in both domains and for the three field subjects.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/sim/person.h"
#include "core/sim/random.h"
#include "core/sim/renderer.h"
#include "core/sim/room.h"

namespace nanotune::sim {
namespace {


// A person standing at the origin facing `facing`, seen from 1.5 m along +x at
// head height (phi = 0 when facing = 0: the person faces the camera).
RenderBuffers RenderFacing(const Appearance& appearance, double facing) {
  Lighting lighting;
  lighting.ambient = 1.0f;  // no shading: what differs is the albedo
  const Room room = MakeUniformRoom(5.0f, 5.0f, 3.0f, 0.5f, lighting);
  BodyPose pose;
  pose.facing = facing;
  const PersonGeometry person = PoseBody(appearance, pose);
  CameraPose camera;
  camera.position = Eigen::Vector3d(1.5, 0.0, HeadCenter(appearance, pose).z() - 0.3);
  camera.yaw = M_PI;
  RenderBuffers buffers;
  Renderer().Render(camera, room, &person, &buffers);
  return buffers;
}

double MeanOver(const cv::Mat& radiance, const cv::Mat& mask) { return cv::mean(radiance, mask)[0]; }

TEST(SimHeadingTest, RandomShirtFrontsStandOutFromTheShirt) {
  for (Domain domain : {Domain::kSim, Domain::kField}) {
    for (uint64_t seed = 0; seed < 200; ++seed) {
      Rng rng(seed);
      const Appearance a = RandomAppearance(domain, rng);
      EXPECT_GE(std::abs(a.shirt_front.albedo - a.materials[kShirt].albedo), 0.25f - 1e-6f) << seed;
      EXPECT_GT(a.shirt_front.half_width, 0.1f);
    }
  }
}

TEST(SimHeadingTest, TheNoseShowsInProfileAndNotFromBehind) {
  const Appearance a = FieldSubjectAppearance(1);
  EXPECT_GT(cv::countNonZero(RenderFacing(a, M_PI / 2).surface == SurfaceOf(BodyPart::kNose)), 0);
  EXPECT_GT(cv::countNonZero(RenderFacing(a, 0.0).surface == SurfaceOf(BodyPart::kNose)), 0);
  EXPECT_EQ(cv::countNonZero(RenderFacing(a, M_PI).surface == SurfaceOf(BodyPart::kNose)), 0);
}

class SimHeadingSubjectTest : public ::testing::TestWithParam<int> {};

// The torso seen from the front and from the back differs by the front strip:
// its mean albedo moves by at least a third of the strip's contrast times the share
// of the visible torso it covers (about a quarter or more).
TEST_P(SimHeadingSubjectTest, FrontAndBackOfTheTorsoDiffer) {
  const int subject = GetParam();
  Appearance a;
  if (subject > 0) {
    a = FieldSubjectAppearance(subject);
  } else {
    Rng rng(42);
    a = RandomAppearance(Domain::kSim, rng);
  }
  const RenderBuffers front = RenderFacing(a, 0.0);
  const RenderBuffers back = RenderFacing(a, M_PI);
  const cv::Mat front_torso = front.surface == SurfaceOf(BodyPart::kTorso), back_torso = back.surface == SurfaceOf(BodyPart::kTorso);
  ASSERT_GT(cv::countNonZero(front_torso), 100);
  ASSERT_GT(cv::countNonZero(back_torso), 100);
  const Material& shirt = a.materials[kShirt];
  const double shirt_mean = 0.5 * (shirt.albedo + shirt.albedo2);
  const double contrast = std::abs(a.shirt_front.albedo - shirt_mean);
  EXPECT_GT(std::abs(MeanOver(front.radiance, front_torso) - MeanOver(back.radiance, back_torso)), contrast / 12)
      << "subject " << subject;
}

INSTANTIATE_TEST_SUITE_P(Subjects, SimHeadingSubjectTest, ::testing::Values(0, 1, 2, 3));

}  // namespace
}  // namespace nanotune::sim
