// Geometry of the rendered world: the pinhole model, occlusion order and mirror
// symmetry. Expected pixels are computed by hand from the camera's definition
// (160x96, 90 degree horizontal field of view => focal length 80 px, principal
// point (80, 48), pixel (col, row) centred at (col + 0.5, row + 0.5)).

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/geometry/pose4.h"
#include "core/data/flight.h"
#include "core/sim/camera.h"
#include "core/sim/person.h"
#include "core/sim/renderer.h"
#include "core/sim/room.h"
#include "core/sim/sensor.h"

namespace nanotune::sim {
namespace {

// The head's centre, seen from the front, is where the nose sticks out.
bool IsHead(uint8_t surface) { return surface == SurfaceOf(BodyPart::kHead) || surface == SurfaceOf(BodyPart::kNose); }

Appearance PlainPerson() {
  Appearance a;
  a.height_m = 1.75f;
  a.hair_style = HairStyle::kNone;
  a.materials[kSkin] = Material{0.6f, 0.6f, Pattern::kPlain, 1.0f};
  a.materials[kShirt] = Material{0.8f, 0.2f, Pattern::kHorizontalStripes, 8.0f};
  a.materials[kPants] = Material{0.3f, 0.3f, Pattern::kPlain, 1.0f};
  a.materials[kShoes] = Material{0.1f, 0.1f, Pattern::kPlain, 1.0f};
  return a;
}

Lighting EvenLight() {
  Lighting lighting;
  lighting.ambient = 0.4f;
  lighting.lights.push_back({Eigen::Vector3f(2.0f, 0.0f, 2.8f), 1.5f});
  return lighting;
}

// Places the person so that its head (frame H) is at `label` seen from `drone`,
// and renders the scene.
RenderBuffers RenderSubjectAt(const geometry::Pose4d& drone, const geometry::Pose4d& label, const Room& room,
                              const std::vector<TexturedBox>& extra_boxes = {}) {
  const Appearance appearance = PlainPerson();
  const geometry::Pose4d head = drone.Compose(label);
  BodyPose pose;
  pose.position = Eigen::Vector2d(head.x, head.y);
  pose.facing = head.phi - M_PI;  // H's x axis leaves through the subject's back
  // Standing straight, the head is above the ground point; the drone is placed
  // relative to the head height that the body model gives.
  const double head_height = HeadCenter(appearance, pose).z();
  Room scene = room;
  for (const TexturedBox& box : extra_boxes) scene.furniture.push_back(box);
  CameraPose camera;
  camera.position = Eigen::Vector3d(drone.x, drone.y, head_height - label.z);
  camera.yaw = drone.phi;
  const PersonGeometry person = PoseBody(appearance, pose);
  RenderBuffers buffers;
  Renderer().Render(camera, scene, &person, &buffers);
  return buffers;
}

TEST(SimCameraTest, FocalLengthFollowsFromTheFieldOfView) {
  const PinholeCamera camera;
  EXPECT_NEAR(camera.focal_px(), 80.0, 1e-9);  // 80 / tan(45 deg)
  EXPECT_NEAR(camera.vertical_fov_rad(), 2.0 * std::atan(48.0 / 80.0), 1e-12);
  const auto pixel = camera.Project(Eigen::Vector3d(2.0, 0.4, 0.25));
  ASSERT_TRUE(pixel.has_value());
  EXPECT_NEAR(pixel->x(), 64.0, 1e-9);  // 80 - 80 * 0.4 / 2
  EXPECT_NEAR(pixel->y(), 38.0, 1e-9);  // 48 - 80 * 0.25 / 2
  EXPECT_FALSE(camera.Project(Eigen::Vector3d(-1.0, 0.0, 0.0)).has_value());
}

struct HeadCase {
  geometry::Pose4d drone;
  geometry::Pose4d label;
  double expected_u, expected_v;  // by hand: u = 80 - 80 y / x, v = 48 - 80 z / x
};

class SimHeadPixelTest : public ::testing::TestWithParam<HeadCase> {};

TEST_P(SimHeadPixelTest, HeadAppearsWhereThePinholeModelPutsIt) {
  const HeadCase& c = GetParam();
  const Room room = MakeUniformRoom(6.0f, 6.0f, 3.0f, 0.5f, EvenLight());
  const RenderBuffers buffers = RenderSubjectAt(c.drone, c.label, room);
  const int col = static_cast<int>(std::floor(c.expected_u));
  const int row = static_cast<int>(std::floor(c.expected_v));
  EXPECT_TRUE(IsHead(buffers.surface.at<uint8_t>(row, col)));
  double sum_u = 0, sum_v = 0;
  int count = 0;
  for (int r = 0; r < buffers.surface.rows; ++r) {
    for (int cc = 0; cc < buffers.surface.cols; ++cc) {
      if (!IsHead(buffers.surface.at<uint8_t>(r, cc))) continue;
      sum_u += cc + 0.5;
      sum_v += r + 0.5;
      ++count;
    }
  }
  ASSERT_GT(count, 10);
  // The neck hides a little of the chin, so the centroid may sit slightly high.
  EXPECT_NEAR(sum_u / count, c.expected_u, 0.6);
  EXPECT_NEAR(sum_v / count, c.expected_v, 1.0);
  // The head's front is about one head half-depth (0.1 m) nearer than its centre.
  const float depth = buffers.depth.at<float>(row, col);
  EXPECT_GT(depth, c.label.x - 0.15);
  EXPECT_LT(depth, c.label.x);
}

INSTANTIATE_TEST_SUITE_P(
    Poses, SimHeadPixelTest,
    ::testing::Values(HeadCase{{0.0, 0.0, 0.0, 0.0}, {2.0, 0.4, 0.25, 0.0}, 64.0, 38.0},
                      HeadCase{{-1.0, 0.5, 0.0, 0.5}, {2.2, -0.5, 0.1, 0.3}, 80.0 + 80.0 * 0.5 / 2.2,
                               48.0 - 80.0 * 0.1 / 2.2},
                      HeadCase{{0.5, -1.0, 0.0, -2.0}, {1.2, 0.6, -0.3, 3.0}, 40.0, 68.0}));

TexturedBox PlainBox(const Eigen::Vector3f& min, const Eigen::Vector3f& max, float radiance) {
  TexturedBox box;
  box.min = min;
  box.max = max;
  for (cv::Mat& face : box.faces) face = cv::Mat(2, 2, CV_32F, cv::Scalar(radiance));
  return box;
}

TEST(SimOcclusionTest, PersonIsInFrontOfTheWallAndBehindANearerBox) {
  const Room room = MakeUniformRoom(5.0f, 5.0f, 3.0f, 0.5f, EvenLight());
  const geometry::Pose4d drone{0.0, 0.0, 0.0, 0.0};
  const geometry::Pose4d label{2.0, 0.0, 0.0, 0.0};  // head straight ahead: pixel (80, 48)
  const RenderBuffers open = RenderSubjectAt(drone, label, room);
  EXPECT_TRUE(IsHead(open.surface.at<uint8_t>(48, 80)));
  EXPECT_LT(open.depth.at<float>(48, 80), 2.0f);
  // Beside the person, the wall 5 m ahead.
  EXPECT_EQ(open.surface.at<uint8_t>(48, 20), kSurfaceShell);
  EXPECT_GT(open.depth.at<float>(48, 20), 4.99f);

  // A box between the camera and the person hides the head...
  const RenderBuffers hidden =
      RenderSubjectAt(drone, label, room, {PlainBox({1.0f, -0.3f, 0.0f}, {1.2f, 0.3f, 2.5f}, 0.9f)});
  EXPECT_EQ(hidden.surface.at<uint8_t>(48, 80), kSurfaceFurniture);
  EXPECT_NEAR(hidden.depth.at<float>(48, 80), 1.0f, 1e-4f);
  EXPECT_NEAR(hidden.radiance.at<float>(48, 80), 0.9f, 1e-6f);
  // ...and a box behind the person does not.
  const RenderBuffers behind =
      RenderSubjectAt(drone, label, room, {PlainBox({3.0f, -0.5f, 0.0f}, {3.5f, 0.5f, 2.5f}, 0.9f)});
  EXPECT_TRUE(IsHead(behind.surface.at<uint8_t>(48, 80)));
  EXPECT_EQ(behind.surface.at<uint8_t>(48, 70), kSurfaceFurniture);  // beside the head: the box, 3 m away
  EXPECT_NEAR(behind.depth.at<float>(48, 70), 3.0f, 1e-4f);
}

TEST(SimMirrorTest, MirroringTheSceneMirrorsTheImage) {
  // A room symmetric about the camera's x-z plane; the person walks mid-stride.
  const Room room = MakeUniformRoom(5.0f, 4.0f, 3.0f, 0.5f, EvenLight());
  const Appearance appearance = PlainPerson();
  BodyPose pose;
  pose.position = Eigen::Vector2d(2.0, 0.45);
  pose.facing = -M_PI + 0.7;
  pose.stride = 0.8;
  pose.gait_phase = 0.9;
  pose.sway = 0.02;
  pose.gesture = 0.6;
  pose.gesture_kind = GestureKind::kWave;
  BodyPose mirrored = pose;
  mirrored.position.y() = -pose.position.y();
  mirrored.facing = -pose.facing;
  mirrored.gait_phase = pose.gait_phase + M_PI;  // left and right legs swap
  mirrored.sway = -pose.sway;
  // A one-armed gesture has no mirror image in the model, so gesture with both.
  pose.gesture_kind = mirrored.gesture_kind = GestureKind::kBothArms;
  CameraPose camera;
  camera.position = Eigen::Vector3d(0.0, 0.0, 1.4);
  const Renderer renderer;
  const Sensor sensor(SensorModelFor(Domain::kSim), data::kFrameSize, 0);
  cv::Mat image, image_mirrored;
  RenderBuffers buffers;
  const PersonGeometry a = PoseBody(appearance, pose);
  renderer.Render(camera, room, &a, &buffers);
  sensor.Expose(buffers.radiance, 0.7f, {}, 1, &image);
  const PersonGeometry b = PoseBody(appearance, mirrored);
  renderer.Render(camera, room, &b, &buffers);
  sensor.Expose(buffers.radiance, 0.7f, {}, 1, &image_mirrored);

  cv::Mat flipped;
  cv::flip(image, flipped, 1);
  cv::Mat difference;
  cv::absdiff(flipped, image_mirrored, difference);
  // The person covers a good part of the frame, and the two images agree to
  // rounding: at most 1% of pixels differ by more than 2 levels.
  EXPECT_GT(cv::countNonZero(image != image_mirrored), 200);
  EXPECT_LE(cv::countNonZero(difference > 2), image.total() / 100);
  EXPECT_LT(cv::mean(difference)[0], 0.3);
}

}  // namespace
}  // namespace nanotune::sim
