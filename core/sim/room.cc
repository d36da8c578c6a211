#include "core/sim/room.h"

#include <algorithm>
#include <cmath>

#include "core/sim/random.h"
#include "core/sim/texture.h"

namespace nanotune::sim {

float Lighting::Irradiance(const Eigen::Vector3f& point, const Eigen::Vector3f& normal) const {
  float irradiance = ambient;
  for (const PointLight& light : lights) {
    const Eigen::Vector3f to_light = light.position - point;
    const float distance2 = to_light.squaredNorm();
    const float cosine = normal.dot(to_light) / std::sqrt(distance2 + 1e-12f);
    // The 0.3 m^2 softening stands for the lamp's size: no singularity near it.
    if (cosine > 0) irradiance += light.intensity * cosine / (distance2 + 0.3f);
  }
  return irradiance;
}

std::array<int, 2> TexturedBox::FaceAxes(int face) {
  switch (face / 2) {
    case 0: return {1, 2};
    case 1: return {0, 2};
    default: return {0, 1};
  }
}

namespace {

cv::Size FaceSize(const TexturedBox& box, int face) {
  const auto [a, b] = TexturedBox::FaceAxes(face);
  const Eigen::Vector3f span = box.max - box.min;
  return cv::Size(std::max(1, static_cast<int>(std::ceil(span[a] / box.texel_m))),
                  std::max(1, static_cast<int>(std::ceil(span[b] / box.texel_m))));
}

std::array<cv::Mat, 6> FlatAlbedo(const TexturedBox& box, float albedo) {
  std::array<cv::Mat, 6> faces;
  for (int f = 0; f < 6; ++f) faces[f] = cv::Mat(FaceSize(box, f), CV_32F, cv::Scalar(albedo));
  return faces;
}

// A texel rectangle on a face from metric ranges along the face's two axes.
cv::Rect FaceRect(const TexturedBox& box, int face, float a0, float a1, float b0, float b1) {
  const auto [a, b] = TexturedBox::FaceAxes(face);
  const float inv = 1.0f / box.texel_m;
  const int c0 = static_cast<int>((a0 - box.min[a]) * inv);
  const int r0 = static_cast<int>((b0 - box.min[b]) * inv);
  return cv::Rect(c0, r0, std::max(1, static_cast<int>((a1 - a0) * inv)),
                  std::max(1, static_cast<int>((b1 - b0) * inv)));
}

struct WallSpan {
  float lo, hi;  // extent along the wall's horizontal texture axis
};

WallSpan SpanOf(const TexturedBox& shell, int wall) {
  const int a = TexturedBox::FaceAxes(wall)[0];
  return {shell.min[a], shell.max[a]};
}

// --- The shell ------------------------------------------------------------------

void PaintSimShell(const TexturedBox& shell, std::array<cv::Mat, 6>& albedo, Rng& rng) {
  const float wall = static_cast<float>(rng.Uniform(0.3, 0.85));
  for (int w = 0; w < 4; ++w) {
    albedo[w].setTo(wall * static_cast<float>(rng.Uniform(0.85, 1.15)));
    // Flat-coloured pictures, crisp and noiseless.
    for (int i = 0, n = rng.UniformInt(0, 2); i < n; ++i) {
      const WallSpan span = SpanOf(shell, w);
      const float at = static_cast<float>(rng.Uniform(span.lo + 0.5, span.hi - 1.5));
      const float z = static_cast<float>(rng.Uniform(1.0, 1.8));
      FillRect(albedo[w], FaceRect(shell, w, at, at + static_cast<float>(rng.Uniform(0.4, 1.2)), z,
                                   z + static_cast<float>(rng.Uniform(0.3, 0.8))),
               static_cast<float>(rng.Uniform(0.1, 0.9)));
    }
    // A clean skirting board and, sometimes, a plain door.
    FillRect(albedo[w], FaceRect(shell, w, shell.min[0] - 20, shell.max[0] + 20, 0.0f, 0.1f), 0.3f);
    if (rng.Bernoulli(0.5)) {
      const WallSpan span = SpanOf(shell, w);
      const float at = static_cast<float>(rng.Uniform(span.lo + 0.5, span.hi - 1.5));
      FillRect(albedo[w], FaceRect(shell, w, at, at + 0.9f, 0.0f, 2.05f), static_cast<float>(rng.Uniform(0.2, 0.6)));
    }
  }
  cv::Mat& floor = albedo[kMinZ];
  const float floor_albedo = static_cast<float>(rng.Uniform(0.3, 0.6));
  switch (rng.UniformInt(0, 2)) {
    case 0: PaintChecker(floor, floor_albedo, 0.6f * floor_albedo, static_cast<int>(0.5f / shell.texel_m)); break;
    case 1: PaintPlanks(floor, floor_albedo, static_cast<int>(0.15f / shell.texel_m), 0.06f, false, rng); break;
    default: PaintTiles(floor, floor_albedo, 0.7f * floor_albedo, static_cast<int>(0.4f / shell.texel_m), 0.0f, rng); break;
  }
  albedo[kMaxZ].setTo(0.85f);
}

void PaintFieldShell(const TexturedBox& shell, std::array<cv::Mat, 6>& albedo,
                     std::array<cv::Mat, 6>& emission, Lighting& lighting, Rng& rng) {
  const bool arena = rng.Bernoulli(0.35);  // a motion-capture arena: dark curtains all round
  const float wall = static_cast<float>(arena ? rng.Uniform(0.08, 0.25) : rng.Uniform(0.2, 0.85));
  for (int w = 0; w < 4; ++w) {
    cv::Mat& tex = albedo[w];
    const WallSpan span = SpanOf(shell, w);
    if (arena) {
      PaintCurtain(tex, wall, 0.35f / shell.texel_m, rng);
    } else {
      tex.setTo(wall * static_cast<float>(rng.Uniform(0.85, 1.15)));
    }
    AddNoise(tex, 30.0f, 4, static_cast<float>(rng.Uniform(0.03, 0.08)), rng);
    FillRect(tex, FaceRect(shell, w, span.lo, span.hi, 0.0f, 0.12f), static_cast<float>(rng.Uniform(0.05, 0.6)));
    for (int i = 0, n = rng.UniformInt(0, 4); i < n; ++i) {  // posters, pictures, whiteboards
      const float width = static_cast<float>(rng.Uniform(0.3, 1.6));
      const float height = static_cast<float>(rng.Uniform(0.3, 1.1));
      const float at = static_cast<float>(rng.Uniform(span.lo + 0.2, span.hi - width - 0.2));
      const float z = static_cast<float>(rng.Uniform(0.9, 1.9));
      PaintPoster(tex, FaceRect(shell, w, at, at + width, z, z + height), rng);
    }
    if (rng.Bernoulli(0.6)) {  // a door with a handle
      const float at = static_cast<float>(rng.Uniform(span.lo + 0.4, span.hi - 1.4));
      const float door = static_cast<float>(rng.Uniform(0.1, 0.8));
      FillRect(tex, FaceRect(shell, w, at, at + 0.95f, 0.0f, 2.1f), door);
      FillRect(tex, FaceRect(shell, w, at + 0.05f, at + 0.9f, 0.0f, 2.05f), door * 1.1f);
      FillRect(tex, FaceRect(shell, w, at + 0.75f, at + 0.85f, 1.0f, 1.05f), 0.9f - 0.6f * door);
    }
    if (!arena && rng.Bernoulli(0.45)) {  // a window: bright, and a light that comes in through it
      const float width = static_cast<float>(rng.Uniform(0.8, 2.0));
      const float at = static_cast<float>(rng.Uniform(span.lo + 0.3, span.hi - width - 0.3));
      const float z0 = static_cast<float>(rng.Uniform(0.8, 1.1));
      const float z1 = std::min(shell.max.z() - 0.2f, z0 + static_cast<float>(rng.Uniform(1.0, 1.6)));
      const cv::Rect glass = FaceRect(shell, w, at, at + width, z0, z1);
      const float brightness = static_cast<float>(rng.Uniform(1.2, 3.0));
      FillRect(emission[w], glass, brightness);
      emission[w](glass & cv::Rect(0, 0, emission[w].cols, emission[w].rows)) +=
          0.4f * brightness * FractalNoise((glass & cv::Rect(0, 0, emission[w].cols, emission[w].rows)).size(), 12.0f, 2, rng);
      FillRect(albedo[w], glass, 0.0f);
      // Window bars (frame) are dark and not emissive.
      const cv::Rect bar = FaceRect(shell, w, at + 0.5f * width - 0.03f, at + 0.5f * width + 0.03f, z0, z1);
      FillRect(emission[w], bar, 0.0f);
      FillRect(albedo[w], bar, 0.3f);
      const int axis = w / 2;
      Eigen::Vector3f position;
      position[axis] = (w % 2 ? shell.max[axis] - 0.8f : shell.min[axis] + 0.8f);
      position[TexturedBox::FaceAxes(w)[0]] = at + 0.5f * width;
      position.z() = 0.5f * (z0 + z1);
      lighting.lights.push_back({position, 0.8f * brightness});
    }
    // Corners darken (ambient occlusion near the floor).
    for (int r = 0; r < std::min(tex.rows, static_cast<int>(0.6f / shell.texel_m)); ++r) {
      tex.row(r) *= 1.0f - 0.35f * std::exp(-(r + 0.5f) * shell.texel_m / 0.15f);
    }
  }
  cv::Mat& floor = albedo[kMinZ];
  const float floor_albedo = static_cast<float>(rng.Uniform(0.1, 0.55));
  switch (rng.UniformInt(0, 3)) {
    case 0: PaintPlanks(floor, floor_albedo, static_cast<int>(rng.Uniform(0.08, 0.2) / shell.texel_m), 0.25f, true, rng); break;
    case 1: floor.setTo(floor_albedo); AddNoise(floor, 3.0f, 2, 0.35f * floor_albedo, rng); break;  // carpet
    case 2: floor.setTo(floor_albedo); AddNoise(floor, 60.0f, 5, 0.3f * floor_albedo, rng); break;  // concrete
    default: PaintTiles(floor, floor_albedo, 0.5f * floor_albedo, static_cast<int>(rng.Uniform(0.3, 0.6) / shell.texel_m), 0.15f, rng); break;
  }
  for (int r = 0; r < floor.rows; ++r) {
    for (int c = 0; c < floor.cols; ++c) {
      const float to_wall = shell.texel_m * static_cast<float>(std::min({r + 0.5, c + 0.5, floor.rows - r - 0.5, floor.cols - c - 0.5}));
      floor.at<float>(r, c) *= 1.0f - 0.3f * std::exp(-to_wall / 0.2f);
    }
  }
  cv::Mat& ceiling = albedo[kMaxZ];
  PaintTiles(ceiling, static_cast<float>(rng.Uniform(0.5, 0.85)), 0.3f, static_cast<int>(0.6f / shell.texel_m), 0.05f, rng);
}

// --- Furniture ------------------------------------------------------------------

// A box standing against wall `wall` (0..3), `gap` from it, `depth` deep into the
// room, spanning [at, at + width] along the wall and [z0, z0 + height].
TexturedBox AgainstWall(const TexturedBox& shell, int wall, float at, float width, float gap,
                        float depth, float z0, float height) {
  TexturedBox box;
  box.texel_m = 0.02f;
  const int normal_axis = wall / 2;
  const int along_axis = TexturedBox::FaceAxes(wall)[0];
  if (wall % 2 == 0) {
    box.min[normal_axis] = shell.min[normal_axis] + gap;
    box.max[normal_axis] = shell.min[normal_axis] + gap + depth;
  } else {
    box.max[normal_axis] = shell.max[normal_axis] - gap;
    box.min[normal_axis] = shell.max[normal_axis] - gap - depth;
  }
  box.min[along_axis] = at;
  box.max[along_axis] = at + width;
  box.min.z() = z0;
  box.max.z() = z0 + height;
  return box;
}

// The face of a box against `wall` that looks into the room.
int FrontFace(int wall) { return wall % 2 == 0 ? wall + 1 : wall - 1; }

struct FurniturePiece {
  TexturedBox box;
  std::array<cv::Mat, 6> albedo;
};

void AddPiece(std::vector<FurniturePiece>& pieces, const TexturedBox& box, float albedo, bool field,
              Rng& rng) {
  FurniturePiece piece{box, FlatAlbedo(box, albedo)};
  if (field) {
    for (auto& face : piece.albedo) AddNoise(face, 6.0f, 3, 0.12f * albedo, rng);
  }
  pieces.push_back(std::move(piece));
}

void AddFurniture(const TexturedBox& shell, bool field, Rng& rng, std::vector<FurniturePiece>& pieces) {
  const int count = field ? rng.UniformInt(5, 11) : rng.UniformInt(2, 5);
  for (int i = 0; i < count; ++i) {
    const int wall = rng.UniformInt(0, 3);
    const WallSpan span = SpanOf(shell, wall);
    const float width = static_cast<float>(rng.Uniform(0.5, 2.0));
    const float at = static_cast<float>(rng.Uniform(span.lo + 0.05, span.hi - width - 0.05));
    const float albedo = static_cast<float>(field ? rng.Uniform(0.05, 0.85) : rng.Uniform(0.15, 0.85));
    const int kind = rng.UniformInt(0, field ? 3 : 2);
    if (kind == 0) {  // cabinet or wardrobe
      const float height = static_cast<float>(rng.Uniform(0.7, 2.2));
      AddPiece(pieces, AgainstWall(shell, wall, at, width, 0.02f, static_cast<float>(rng.Uniform(0.35, 0.7)), 0.0f, height),
               albedo, field, rng);
      if (field) {  // door seams
        FurniturePiece& piece = pieces.back();
        cv::Mat& front = piece.albedo[FrontFace(wall)];
        for (int c = front.cols / 2; c < front.cols; c += std::max(2, front.cols / 2)) front.col(c) *= 0.4f;
      }
    } else if (kind == 1) {  // bookshelf
      AddPiece(pieces, AgainstWall(shell, wall, at, width, 0.02f, 0.35f, 0.0f, static_cast<float>(rng.Uniform(1.0, 2.2))),
               albedo, field, rng);
      PaintBookshelf(pieces.back().albedo[FrontFace(wall)], static_cast<int>(0.35f / 0.02f), rng);
    } else if (kind == 2) {  // table: a top and four legs
      const float depth = static_cast<float>(rng.Uniform(0.6, 0.9));
      const float gap = static_cast<float>(rng.Uniform(0.02, 0.95 - depth));
      const float height = static_cast<float>(rng.Uniform(0.68, 0.78));
      AddPiece(pieces, AgainstWall(shell, wall, at, width, gap, depth, height - 0.04f, 0.04f), albedo, field, rng);
      for (float along : {at + 0.03f, at + width - 0.08f}) {
        for (float into : {gap + 0.03f, gap + depth - 0.08f}) {
          AddPiece(pieces, AgainstWall(shell, wall, along, 0.05f, into, 0.05f, 0.0f, height - 0.04f), 0.5f * albedo,
                   field, rng);
        }
      }
      if (field) {  // things on the table
        for (int k = 0, n = rng.UniformInt(0, 3); k < n; ++k) {
          const float w = static_cast<float>(rng.Uniform(0.1, 0.4));
          AddPiece(pieces, AgainstWall(shell, wall, at + static_cast<float>(rng.Uniform(0.0, width - w)), w,
                                       gap + static_cast<float>(rng.Uniform(0.0, depth - 0.3)), 0.25f, height,
                                       static_cast<float>(rng.Uniform(0.05, 0.45))),
                   static_cast<float>(rng.Uniform(0.05, 0.95)), field, rng);
        }
      }
    } else {  // sofa: seat and back
      const float depth = static_cast<float>(rng.Uniform(0.7, 0.9));
      AddPiece(pieces, AgainstWall(shell, wall, at, width, 0.02f, depth, 0.0f, 0.45f), albedo, field, rng);
      AddPiece(pieces, AgainstWall(shell, wall, at, width, 0.02f, 0.2f, 0.45f, 0.4f), 0.9f * albedo, field, rng);
    }
  }
  if (field) {  // clutter on the floor near the walls
    for (int i = 0, n = rng.UniformInt(4, 14); i < n; ++i) {
      const int wall = rng.UniformInt(0, 3);
      const WallSpan span = SpanOf(shell, wall);
      const float size = static_cast<float>(rng.Uniform(0.15, 0.5));
      AddPiece(pieces, AgainstWall(shell, wall, static_cast<float>(rng.Uniform(span.lo + 0.05, span.hi - size - 0.05)), size,
                                   static_cast<float>(rng.Uniform(0.02, 0.9 - size)), size, 0.0f,
                                   static_cast<float>(rng.Uniform(0.1, 0.6))),
               static_cast<float>(rng.Uniform(0.05, 0.95)), field, rng);
    }
  }
}

// Contact shadows: the floor under and around furniture is darker.
void DarkenUnderFurniture(const TexturedBox& shell, const std::vector<FurniturePiece>& pieces, float factor,
                          cv::Mat& floor) {
  for (const FurniturePiece& piece : pieces) {
    if (piece.box.min.z() > 0.01f) continue;
    ScaleRect(floor, FaceRect(shell, kMinZ, piece.box.min.x() - 0.05f, piece.box.max.x() + 0.05f,
                              piece.box.min.y() - 0.05f, piece.box.max.y() + 0.05f),
              factor);
  }
}

}  // namespace

void BakeLighting(const std::array<cv::Mat, 6>& albedo, const std::array<cv::Mat, 6>& emission,
                  const Lighting& lighting, bool inward, TexturedBox* box) {
  for (int face = 0; face < 6; ++face) {
    const int axis = face / 2;
    const auto [a, b] = TexturedBox::FaceAxes(face);
    Eigen::Vector3f normal = Eigen::Vector3f::Zero();
    normal[axis] = (face % 2 ? 1.0f : -1.0f) * (inward ? -1.0f : 1.0f);
    cv::Mat& out = box->faces[face];
    out.create(albedo[face].size(), CV_32F);
    Eigen::Vector3f point;
    point[axis] = face % 2 ? box->max[axis] : box->min[axis];
    for (int r = 0; r < out.rows; ++r) {
      point[b] = box->min[b] + (r + 0.5f) * box->texel_m;
      for (int c = 0; c < out.cols; ++c) {
        point[a] = box->min[a] + (c + 0.5f) * box->texel_m;
        float value = std::max(0.0f, albedo[face].at<float>(r, c)) * lighting.Irradiance(point, normal);
        if (!emission[face].empty()) value += emission[face].at<float>(r, c);
        out.at<float>(r, c) = value;
      }
    }
  }
}

Room MakeRoom(Domain domain, uint64_t seed) {
  Rng rng(seed);
  const bool field = domain == Domain::kField;
  Room room;
  const float size_x = static_cast<float>(rng.Uniform(7.5, 12.0));
  const float size_y = static_cast<float>(rng.Uniform(7.5, 12.0));
  const float height = static_cast<float>(field ? rng.Uniform(2.7, 4.0) : rng.Uniform(2.6, 3.2));
  room.shell.min = Eigen::Vector3f(-0.5f * size_x, -0.5f * size_y, 0.0f);
  room.shell.max = Eigen::Vector3f(0.5f * size_x, 0.5f * size_y, height);
  room.shell.texel_m = 0.03f;
  std::array<cv::Mat, 6> albedo = FlatAlbedo(room.shell, 0.5f);
  std::array<cv::Mat, 6> emission;
  for (int f = 0; f < 6; ++f) emission[f] = cv::Mat::zeros(albedo[f].size(), CV_32F);

  if (field) {
    room.lighting.ambient = static_cast<float>(rng.Uniform(0.08, 0.25));
    PaintFieldShell(room.shell, albedo, emission, room.lighting, rng);
    for (int i = 0, n = rng.UniformInt(2, 6); i < n; ++i) {
      const Eigen::Vector3f position(static_cast<float>(rng.Uniform(room.shell.min.x() + 0.5, room.shell.max.x() - 0.5)),
                                     static_cast<float>(rng.Uniform(room.shell.min.y() + 0.5, room.shell.max.y() - 0.5)),
                                     height - 0.25f);
      const float intensity = static_cast<float>(rng.Uniform(0.6, 2.5));
      room.lighting.lights.push_back({position, intensity});
      // The lamp itself is a bright patch on the ceiling.
      FillRect(emission[kMaxZ], FaceRect(room.shell, kMaxZ, position.x() - 0.3f, position.x() + 0.3f,
                                         position.y() - 0.3f, position.y() + 0.3f),
               1.5f * intensity);
    }
    room.description = "field room " + std::to_string(size_x).substr(0, 4) + " x " + std::to_string(size_y).substr(0, 4) + " m";
  } else {
    // Game-engine lighting: ambient and one to four soft overhead lights, of a
    // strength that varies from room to room, so that the pretrained network sees
    // people lit from many sides and scenes of many brightnesses (the camera's
    // auto-exposure then sets the level, as in the field).
    room.lighting.ambient = static_cast<float>(rng.Uniform(0.25, 0.9));
    for (int i = 0, n = rng.UniformInt(1, 4); i < n; ++i) {
      const Eigen::Vector3f position(static_cast<float>(rng.Uniform(room.shell.min.x() + 0.5, room.shell.max.x() - 0.5)),
                                     static_cast<float>(rng.Uniform(room.shell.min.y() + 0.5, room.shell.max.y() - 0.5)),
                                     height - 0.1f);
      room.lighting.lights.push_back({position, static_cast<float>(rng.Uniform(0.2, 1.5))});
    }
    PaintSimShell(room.shell, albedo, rng);
    room.description = "sim room " + std::to_string(size_x).substr(0, 4) + " x " + std::to_string(size_y).substr(0, 4) + " m";
  }

  std::vector<FurniturePiece> pieces;
  AddFurniture(room.shell, field, rng, pieces);
  DarkenUnderFurniture(room.shell, pieces, field ? 0.45f : 0.8f, albedo[kMinZ]);
  BakeLighting(albedo, emission, room.lighting, /*inward=*/true, &room.shell);
  const std::array<cv::Mat, 6> no_emission;
  for (FurniturePiece& piece : pieces) {
    BakeLighting(piece.albedo, no_emission, room.lighting, /*inward=*/false, &piece.box);
    room.furniture.push_back(std::move(piece.box));
  }

  room.subject_min = room.shell.min.head<2>() + Eigen::Vector2f::Constant(3.0f);
  room.subject_max = room.shell.max.head<2>() - Eigen::Vector2f::Constant(3.0f);
  room.drone_min = room.shell.min.head<2>() + Eigen::Vector2f::Constant(1.0f);
  room.drone_max = room.shell.max.head<2>() - Eigen::Vector2f::Constant(1.0f);
  return room;
}

void AddClutter(Room* room, int count, uint64_t seed) {
  Rng rng(seed);
  const TexturedBox& shell = room->shell;
  std::vector<FurniturePiece> pieces;
  for (int i = 0; i < count; ++i) {
    const int wall = rng.UniformInt(0, 3);
    const WallSpan span = SpanOf(shell, wall);
    const float at = static_cast<float>(rng.Uniform(span.lo + 0.3, span.hi - 0.9));
    const float gap = static_cast<float>(rng.Uniform(0.1, 0.5));
    const float albedo = static_cast<float>(rng.Uniform(0.03, 0.9));
    const int kind = rng.UniformInt(0, 2);
    if (kind == 0) {  // a tripod or light stand: a pole and a head
      const float height = static_cast<float>(rng.Uniform(1.4, 2.6));
      AddPiece(pieces, AgainstWall(shell, wall, at, 0.04f, gap, 0.04f, 0.0f, height), 0.3f * albedo, true, rng);
      AddPiece(pieces, AgainstWall(shell, wall, at - 0.08f, 0.2f, gap - 0.06f, 0.16f, height, 0.15f), albedo, true, rng);
    } else if (kind == 1) {  // a monitor on a stand
      const float base = static_cast<float>(rng.Uniform(0.8, 1.4));
      AddPiece(pieces, AgainstWall(shell, wall, at + 0.25f, 0.06f, gap, 0.06f, 0.0f, base), 0.5f * albedo, true, rng);
      AddPiece(pieces, AgainstWall(shell, wall, at, 0.56f, gap, 0.06f, base, 0.34f),
               static_cast<float>(rng.Uniform(0.02, 0.1)), true, rng);
    } else {  // boxes stacked on the floor
      float z = 0.0f;
      for (int k = 0, n = rng.UniformInt(1, 4); k < n; ++k) {
        const float size = static_cast<float>(rng.Uniform(0.25, 0.5));
        AddPiece(pieces, AgainstWall(shell, wall, at + static_cast<float>(rng.Uniform(0.0, 0.1)), size, gap, size, z, size),
                 static_cast<float>(rng.Uniform(0.1, 0.9)), true, rng);
        z += size;
      }
    }
  }
  const std::array<cv::Mat, 6> no_emission;
  for (FurniturePiece& piece : pieces) {
    BakeLighting(piece.albedo, no_emission, room->lighting, /*inward=*/false, &piece.box);
    room->furniture.push_back(std::move(piece.box));
  }
}

Room MakeUniformRoom(float half_x, float half_y, float height, float albedo, const Lighting& lighting) {
  Room room;
  room.description = "uniform room";
  room.shell.min = Eigen::Vector3f(-half_x, -half_y, 0.0f);
  room.shell.max = Eigen::Vector3f(half_x, half_y, height);
  room.shell.texel_m = 0.03f;
  room.lighting = lighting;
  BakeLighting(FlatAlbedo(room.shell, albedo), {}, lighting, /*inward=*/true, &room.shell);
  room.subject_min = room.shell.min.head<2>() + Eigen::Vector2f::Constant(std::min(half_x, half_y) * 0.5f);
  room.subject_max = room.shell.max.head<2>() - Eigen::Vector2f::Constant(std::min(half_x, half_y) * 0.5f);
  room.drone_min = room.shell.min.head<2>() + Eigen::Vector2f::Constant(0.2f);
  room.drone_max = room.shell.max.head<2>() - Eigen::Vector2f::Constant(0.2f);
  return room;
}

}  // namespace nanotune::sim
