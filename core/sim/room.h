#pragma once
// Rooms of the simulated world: an axis-aligned shell (walls, floor, ceiling),
// furniture and clutter as axis-aligned boxes, and a few point lights. Static
// lighting is baked into each face's texture when the room is made, so that
// rendering a wall is one texture look-up; the person is shaded per pixel with
// the same lights (core/sim/renderer.h).

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/sim/domain.h"

namespace nanotune::sim {

struct PointLight {
  Eigen::Vector3f position = Eigen::Vector3f::Zero();
  float intensity = 1.0f;  // irradiance at 1 m, facing the light
};

struct Lighting {
  float ambient = 0.5f;  // irradiance from every direction
  std::vector<PointLight> lights;

  // Irradiance on a surface at `point` with unit normal `normal` (no shadows).
  float Irradiance(const Eigen::Vector3f& point, const Eigen::Vector3f& normal) const;
};

// Faces of an axis-aligned box, in this order.
enum BoxFace { kMinX = 0, kMaxX, kMinY, kMaxY, kMinZ, kMaxZ };

// A textured axis-aligned box. Face textures (CV_32F, baked radiance) are laid
// out on the face's two other axes in increasing order: x faces (y, z), y faces
// (x, z), z faces (x, y); texel (row, col) covers [min_a + col * texel_m, ...).
struct TexturedBox {
  Eigen::Vector3f min = Eigen::Vector3f::Zero();
  Eigen::Vector3f max = Eigen::Vector3f::Ones();
  float texel_m = 0.025f;
  std::array<cv::Mat, 6> faces;

  // The two texture axes of a face (0 = x, 1 = y, 2 = z).
  static std::array<int, 2> FaceAxes(int face);
  // Looks up a face's texture at a point on that face (clamped at the edges).
  // Inline: the renderer calls it for every pixel.
  float Sample(int face, const Eigen::Vector3f& point) const {
    const cv::Mat& texture = faces[face];
    const int a = face < 2 ? 1 : 0;
    const int b = face < 4 ? 2 : 1;
    const float inv = 1.0f / texel_m;
    int col = static_cast<int>((point[a] - min[a]) * inv);
    int row = static_cast<int>((point[b] - min[b]) * inv);
    col = col < 0 ? 0 : (col >= texture.cols ? texture.cols - 1 : col);
    row = row < 0 ? 0 : (row >= texture.rows ? texture.rows - 1 : row);
    return reinterpret_cast<const float*>(texture.data + row * texture.step[0])[col];
  }
};

struct Room {
  std::string description;
  TexturedBox shell;  // seen from inside
  std::vector<TexturedBox> furniture;  // seen from outside
  Lighting lighting;
  // Where the subject may stand and where the drone may fly (x, y in metres),
  // so that the drone keeps clear of the walls and furniture.
  Eigen::Vector2f subject_min, subject_max;
  Eigen::Vector2f drone_min, drone_max;
};

// A random room of the domain's kind: `sim` rooms are clean (flat colours,
// regular tiles, uniform lighting); `field` rooms have noisy textures, posters,
// doors, windows, clutter and a few uneven point lights.
Room MakeRoom(Domain domain, uint64_t seed);

// Adds `pieces` of lab clutter to a made room, near its walls (within 0.9 m, where
// neither drone nor subject goes): camera tripods and light stands (a thin pole with
// a head), monitors on stands, stacks of boxes, lit with the room's lights.
void AddClutter(Room* room, int pieces, uint64_t seed);

// A bare room of one uniform albedo (walls, floor, ceiling alike), for tests: the
// shell spans [-half_x, half_x] x [-half_y, half_y] x [0, height].
Room MakeUniformRoom(float half_x, float half_y, float height, float albedo,
                     const Lighting& lighting);

// Bakes `lighting` into albedo textures: radiance = albedo * irradiance (+ the
// emission already in `emission`, if not empty). `inward` says whether face
// normals point into the box (a room shell) or out of it (furniture).
void BakeLighting(const std::array<cv::Mat, 6>& albedo, const std::array<cv::Mat, 6>& emission,
                  const Lighting& lighting, bool inward, TexturedBox* box);

}  // namespace nanotune::sim
