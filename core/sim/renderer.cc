#include "core/sim/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace nanotune::sim {

namespace {

constexpr float kNear = 0.02f;  // metres in front of the camera

struct ScreenRect {
  int c0 = 0, c1 = 0, r0 = 0, r1 = 0;  // [c0, c1) x [r0, r1)
};

// The pixels whose centres may see a box given in camera coordinates by its
// centre and half-extents (camera x forward, y left, z up).
ScreenRect ProjectBox(const PinholeCamera& camera, const Eigen::Vector3f& center, const Eigen::Vector3f& half) {
  ScreenRect rect;
  if (center.x() + half.x() <= kNear) return rect;  // wholly behind
  if (center.x() - half.x() <= kNear) return ScreenRect{0, camera.width, 0, camera.height};
  const float f = static_cast<float>(camera.focal_px());
  const float cx = static_cast<float>(camera.cx());
  const float cy = static_cast<float>(camera.cy());
  float u_min = std::numeric_limits<float>::max(), u_max = -u_min, v_min = u_min, v_max = -u_min;
  for (int corner = 0; corner < 8; ++corner) {
    const float x = center.x() + ((corner & 1) ? half.x() : -half.x());
    const float y = center.y() + ((corner & 2) ? half.y() : -half.y());
    const float z = center.z() + ((corner & 4) ? half.z() : -half.z());
    const float u = cx - f * y / x;
    const float v = cy - f * z / x;
    u_min = std::min(u_min, u);
    u_max = std::max(u_max, u);
    v_min = std::min(v_min, v);
    v_max = std::max(v_max, v);
  }
  // Pixel centres are at col + 0.5: pixels [floor(u_min - 0.5), ceil(u_max - 0.5)].
  rect.c0 = std::max(0, static_cast<int>(std::floor(u_min - 0.5f)));
  rect.c1 = std::min(camera.width, static_cast<int>(std::ceil(u_max - 0.5f)) + 1);
  rect.r0 = std::max(0, static_cast<int>(std::floor(v_min - 0.5f)));
  rect.r1 = std::min(camera.height, static_cast<int>(std::ceil(v_max - 0.5f)) + 1);
  return rect;
}

}  // namespace

Renderer::Renderer(const PinholeCamera& camera) : camera_(camera) {
  ray_y_.resize(static_cast<size_t>(camera.width) * camera.height);
  ray_z_.resize(ray_y_.size());
  for (int r = 0; r < camera.height; ++r) {
    for (int c = 0; c < camera.width; ++c) {
      const Eigen::Vector3d ray = camera.PixelRay(c, r);
      ray_y_[r * camera.width + c] = static_cast<float>(ray.y());
      ray_z_[r * camera.width + c] = static_cast<float>(ray.z());
    }
  }
}

void Renderer::Render(const CameraPose& pose, const Room& room, const PersonGeometry* person,
                      RenderBuffers* out) const {
  const int width = camera_.width;
  const int height = camera_.height;
  out->radiance.create(height, width, CV_32F);
  out->depth.create(height, width, CV_32F);
  out->surface.create(height, width, CV_8U);
  const Eigen::Matrix3f world_from_camera = pose.WorldFromCamera().cast<float>();
  const Eigen::Vector3f origin = pose.position.cast<float>();
  const Eigen::Vector3f r0 = world_from_camera.col(0), r1 = world_from_camera.col(1), r2 = world_from_camera.col(2);
  auto world_ray = [&](int index) -> Eigen::Vector3f { return r0 + ray_y_[index] * r1 + ray_z_[index] * r2; };

  // World ray directions and their inverses, once per frame (reused by every pass).
  thread_local std::vector<float> ray_buffer;
  const size_t pixels = static_cast<size_t>(width) * height;
  ray_buffer.resize(6 * pixels);
  float* const dir = ray_buffer.data();           // x, y, z interleaved
  float* const inv_dir = ray_buffer.data() + 3 * pixels;
  for (size_t i = 0; i < pixels; ++i) {
    const Eigen::Vector3f d = world_ray(static_cast<int>(i));
    for (int axis = 0; axis < 3; ++axis) {
      dir[3 * i + axis] = d[axis];
      // A huge finite inverse for axis-parallel rays keeps the slab tests simple.
      inv_dir[3 * i + axis] = std::abs(d[axis]) > 1e-12f ? 1.0f / d[axis] : std::copysign(1e12f, d[axis]);
    }
  }

  // 1. The shell, with the person's blob shadow on the floor.
  const TexturedBox& shell = room.shell;
  const bool shadow = person != nullptr;
  const Eigen::Vector2f shadow_center = shadow ? person->ground : Eigen::Vector2f::Zero();
  const float shadow_inv_r2 = shadow ? 1.0f / (person->shadow_radius * person->shadow_radius) : 0.0f;
  for (int r = 0; r < height; ++r) {
    float* radiance = out->radiance.ptr<float>(r);
    float* depth = out->depth.ptr<float>(r);
    uint8_t* surface = out->surface.ptr<uint8_t>(r);
    for (int c = 0; c < width; ++c) {
      const size_t i = static_cast<size_t>(r) * width + c;
      const float* inv = inv_dir + 3 * i;
      float t_min = std::numeric_limits<float>::max();
      int face = kMaxZ;
      for (int axis = 0; axis < 3; ++axis) {
        const bool positive = inv[axis] > 0.0f;
        const float t = ((positive ? shell.max[axis] : shell.min[axis]) - origin[axis]) * inv[axis];
        if (t < t_min) {
          t_min = t;
          face = 2 * axis + (positive ? 1 : 0);
        }
      }
      const Eigen::Vector3f p = origin + t_min * Eigen::Vector3f(dir[3 * i], dir[3 * i + 1], dir[3 * i + 2]);
      float value = shell.Sample(face, p);
      if (shadow && face == kMinZ) {
        const float q = (p.head<2>() - shadow_center).squaredNorm() * shadow_inv_r2;
        if (q < 6.0f) value *= 1.0f - 0.45f * std::exp(-q);
      }
      radiance[c] = value;
      depth[c] = t_min;
      surface[c] = kSurfaceShell;
    }
  }

  const Eigen::Matrix3f camera_from_world = world_from_camera.transpose();
  // 2. Furniture: slab tests inside each box's screen rectangle.
  for (const TexturedBox& box : room.furniture) {
    const Eigen::Vector3f center = 0.5f * (box.min + box.max);
    const Eigen::Vector3f half_world = 0.5f * (box.max - box.min);
    const Eigen::Vector3f rect_center = camera_from_world * (center - origin);
    const Eigen::Vector3f rect_half = camera_from_world.cwiseAbs() * half_world;
    const ScreenRect rect = ProjectBox(camera_, rect_center, rect_half);
    const Eigen::Vector3f lo = box.min - origin, hi = box.max - origin;
    for (int r = rect.r0; r < rect.r1; ++r) {
      float* depth_row = out->depth.ptr<float>(r);
      for (int c = rect.c0; c < rect.c1; ++c) {
        const size_t i = static_cast<size_t>(r) * width + c;
        const float* inv = inv_dir + 3 * i;
        float t_near = -std::numeric_limits<float>::max();
        float t_far = std::numeric_limits<float>::max();
        int face = 0;
        for (int axis = 0; axis < 3; ++axis) {
          const bool positive = inv[axis] > 0.0f;
          // Travelling in +axis, the ray enters through the min face.
          const float t_enter = (positive ? lo[axis] : hi[axis]) * inv[axis];
          const float t_exit = (positive ? hi[axis] : lo[axis]) * inv[axis];
          if (t_enter > t_near) {
            t_near = t_enter;
            face = 2 * axis + (positive ? 0 : 1);
          }
          t_far = std::min(t_far, t_exit);
        }
        if (t_near > t_far || t_near <= kNear || t_near >= depth_row[c]) continue;
        const Eigen::Vector3f p = origin + t_near * Eigen::Vector3f(dir[3 * i], dir[3 * i + 1], dir[3 * i + 2]);
        out->radiance.at<float>(r, c) = box.Sample(face, p);
        depth_row[c] = t_near;
        out->surface.at<uint8_t>(r, c) = kSurfaceFurniture;
      }
    }
  }

  if (person == nullptr) return;
  // 3. The person: ray-ellipsoid tests in each part's unit-sphere frame.
  for (const Ellipsoid& part : person->parts) {
    const Eigen::Vector3f unit_origin = part.to_unit * (origin - part.center);
    const float c_term = unit_origin.squaredNorm() - 1.0f;
    if (c_term <= 0.0f) continue;  // the camera is inside this part: do not draw it
    const Eigen::Vector3f rect_center = camera_from_world * (part.center - origin);
    const Eigen::Vector3f rect_half = (camera_from_world * part.axes).rowwise().norm();
    const ScreenRect rect = ProjectBox(camera_, rect_center, rect_half);
    if (rect.c0 >= rect.c1 || rect.r0 >= rect.r1) continue;
    const Eigen::Matrix3f unit_from_camera = part.to_unit * world_from_camera;
    const Eigen::Vector3f a0 = unit_from_camera.col(0), a1 = unit_from_camera.col(1), a2 = unit_from_camera.col(2);
    Material material = person->materials[part.material];
    if (part.part == BodyPart::kHead) material.pattern = Pattern::kFace;
    // The torso's front differs from its back (neckline, front strip): a cue to
    // which way the person faces, as on real people.
    const bool torso = part.part == BodyPart::kTorso;
    const Eigen::Matrix3f normal_from_unit = part.to_unit.transpose();
    for (int r = rect.r0; r < rect.r1; ++r) {
      for (int c = rect.c0; c < rect.c1; ++c) {
        const int index = r * width + c;
        const Eigen::Vector3f dp = a0 + ray_y_[index] * a1 + ray_z_[index] * a2;
        const float a = dp.squaredNorm();
        const float b = unit_origin.dot(dp);
        const float discriminant = b * b - a * c_term;
        if (discriminant < 0.0f) continue;
        const float t = (-b - std::sqrt(discriminant)) / a;
        float& depth = out->depth.at<float>(r, c);
        if (t <= kNear || t >= depth) continue;
        const Eigen::Vector3f unit = unit_origin + t * dp;
        const Eigen::Vector3f normal = (normal_from_unit * unit).normalized();
        const Eigen::Vector3f p = origin + t * Eigen::Vector3f(dir[3 * index], dir[3 * index + 1], dir[3 * index + 2]);
        const float albedo = torso ? TorsoAlbedoAt(*person, unit, p) : material.AlbedoAt(unit, p);
        out->radiance.at<float>(r, c) = albedo * room.lighting.Irradiance(p, normal);
        depth = t;
        out->surface.at<uint8_t>(r, c) = SurfaceOf(part.part);
      }
    }
  }
}

}  // namespace nanotune::sim
