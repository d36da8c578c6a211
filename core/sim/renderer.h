#pragma once
// A small ray caster for the simulated world: per pixel, the nearest of the room
// shell, the furniture boxes and the person's ellipsoids (a depth buffer gives
// the occlusion order). Static surfaces carry baked lighting; the person is
// shaded per pixel (Lambert, the room's lights, no shadows) and casts a soft
// blob shadow on the floor. Each primitive is only tested inside its projected
// screen rectangle, which keeps a 160x96 frame well under a millisecond.

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/sim/camera.h"
#include "core/sim/person.h"
#include "core/sim/room.h"

namespace nanotune::sim {

// What a pixel sees (RenderBuffers::surface).
inline constexpr uint8_t kSurfaceShell = 0;
inline constexpr uint8_t kSurfaceFurniture = 1;
inline constexpr uint8_t kSurfacePersonBase = 2;  // + static_cast<uint8_t>(BodyPart)

// The surface code of a pixel that sees `part` of the person.
inline constexpr uint8_t SurfaceOf(BodyPart part) {
  return static_cast<uint8_t>(kSurfacePersonBase + static_cast<uint8_t>(part));
}

struct RenderBuffers {
  cv::Mat radiance;  // CV_32F, linear scene radiance
  cv::Mat depth;     // CV_32F, distance along the optical axis (camera x), metres
  cv::Mat surface;   // CV_8U, kSurface* codes
};

class Renderer {
 public:
  explicit Renderer(const PinholeCamera& camera = {});

  const PinholeCamera& camera() const { return camera_; }

  // Renders the room (and the person, when given) from `pose`. The camera must be
  // inside the room's shell.
  void Render(const CameraPose& pose, const Room& room, const PersonGeometry* person,
              RenderBuffers* out) const;

 private:
  PinholeCamera camera_;
  // Per pixel, the camera-frame ray (1, ry, rz) through its centre.
  std::vector<float> ray_y_;
  std::vector<float> ray_z_;
};

}  // namespace nanotune::sim
