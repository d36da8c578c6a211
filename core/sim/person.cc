#include "core/sim/person.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Geometry>

namespace nanotune::sim {

float Material::AlbedoAt(const Eigen::Vector3f& unit, const Eigen::Vector3f& world) const {
  // Patterns are even in unit.y, so a mirrored person looks mirrored.
  switch (pattern) {
    case Pattern::kPlain:
      return albedo;
    case Pattern::kHorizontalStripes:
      return std::sin(2.0f * float(M_PI) * frequency * world.z()) > 0 ? albedo : albedo2;
    case Pattern::kVerticalStripes:
      return std::cos(float(M_PI) * frequency * unit.y()) > 0 ? albedo : albedo2;
    case Pattern::kChecks:
      return (std::sin(2.0f * float(M_PI) * frequency * world.z()) > 0) !=
                     (std::cos(float(M_PI) * 0.5f * frequency * unit.y()) > 0)
                 ? albedo
                 : albedo2;
    case Pattern::kLogo:
      return unit.x() > 0.55f && std::abs(unit.y()) < 0.5f && unit.z() > -0.1f && unit.z() < 0.5f ? albedo2
                                                                                                  : albedo;
    case Pattern::kFace: {
      // Eyes and brows, dark whatever the skin; the mouth; the rest is skin.
      if (unit.x() > 0.6f && unit.z() > 0.0f && unit.z() < 0.34f && std::abs(std::abs(unit.y()) - 0.38f) < 0.17f) {
        return std::min(0.25f * albedo, 0.06f);
      }
      if (unit.x() > 0.7f && unit.z() > -0.55f && unit.z() < -0.32f && std::abs(unit.y()) < 0.3f) {
        return 0.5f * albedo;
      }
      return albedo;
    }
  }
  return albedo;
}

float TorsoAlbedoAt(const PersonGeometry& person, const Eigen::Vector3f& unit, const Eigen::Vector3f& world) {
  if (unit.x() > 0.3f && unit.z() > 0.8f) return person.materials[kSkin].albedo;  // neckline
  const ShirtFront& front = person.shirt_front;
  if (unit.x() > 0.0f && std::abs(unit.y()) < front.half_width && unit.z() > front.z_min && unit.z() < front.z_max) {
    return front.albedo;
  }
  return person.materials[kShirt].AlbedoAt(unit, world);
}

Ellipsoid MakeEllipsoid(const Eigen::Vector3f& center, const Eigen::Matrix3f& rotation,
                        const Eigen::Vector3f& semi_axes, uint8_t material, BodyPart part) {
  Ellipsoid e;
  e.center = center;
  e.axes = rotation * semi_axes.asDiagonal();
  e.to_unit = semi_axes.cwiseInverse().asDiagonal() * rotation.transpose();
  e.material = material;
  e.part = part;
  return e;
}

namespace {

// Proportions of a person of height h (anthropometric fractions of height).
struct Skeleton {
  float h, build;
  float ankle_z() const { return 0.04f * h; }
  float knee_z() const { return 0.285f * h; }
  float hip_z() const { return 0.52f * h; }
  float shoulder_z() const { return 0.815f * h; }
  float head_z() const { return 0.935f * h; }
  float hip_half_width() const { return 0.052f * h * build; }
  float shoulder_half_width() const { return 0.105f * h * build; }
  Eigen::Vector3f head_semi() const { return Eigen::Vector3f(0.057f, 0.046f, 0.066f) * h; }
};

struct Posed {
  // Person frame (x forward, y left, z up, origin on the ground) to world.
  Eigen::Matrix3f rotation;
  Eigen::Vector3f origin;
  Eigen::Vector3f forward;
  Eigen::Vector3f ToWorld(const Eigen::Vector3f& local) const { return origin + rotation * local; }
};

// A limb between two joints (person frame), `radius` thick.
Ellipsoid Limb(const Posed& posed, const Eigen::Vector3f& from, const Eigen::Vector3f& to, float radius,
               uint8_t material, BodyPart part) {
  const Eigen::Vector3f a = posed.ToWorld(from);
  const Eigen::Vector3f b = posed.ToWorld(to);
  const float length = (b - a).norm();
  const Eigen::Vector3f z = (b - a) / std::max(length, 1e-6f);
  Eigen::Vector3f x = posed.forward - posed.forward.dot(z) * z;
  if (x.norm() < 1e-3f) x = Eigen::Vector3f::UnitZ() - z.z() * z;
  x.normalize();
  Eigen::Matrix3f rotation;
  rotation << x, z.cross(x), z;
  return MakeEllipsoid(0.5f * (a + b), rotation, Eigen::Vector3f(radius, radius, 0.5f * length + 0.3f * radius),
                       material, part);
}

Eigen::Vector3f Downward(float swing, float abduction, float side) {
  // Down, swung forward by `swing` and out to `side` (+1 left) by `abduction`.
  return Eigen::Vector3f(std::sin(swing) * std::cos(abduction), side * std::sin(abduction),
                         -std::cos(swing) * std::cos(abduction));
}

// A unit vector perpendicular to `dir`, towards `toward` as far as possible.
Eigen::Vector3f Perpendicular(const Eigen::Vector3f& dir, const Eigen::Vector3f& toward) {
  Eigen::Vector3f p = toward - toward.dot(dir) * dir;
  return p.norm() < 1e-4f ? Eigen::Vector3f(Eigen::Vector3f::UnitX()) : Eigen::Vector3f(p.normalized());
}

}  // namespace

Eigen::Vector3d HeadCenter(const Appearance& appearance, const BodyPose& pose) {
  const Skeleton s{appearance.height_m, appearance.build};
  const double bob = 0.012 * s.h * pose.stride * std::cos(2.0 * pose.gait_phase);
  const double c = std::cos(pose.facing), si = std::sin(pose.facing);
  // The sway is sideways (person y); the head sits on the body's vertical axis.
  return Eigen::Vector3d(pose.position.x() - si * pose.sway, pose.position.y() + c * pose.sway, s.head_z() + bob);
}

PersonGeometry PoseBody(const Appearance& appearance, const BodyPose& pose) {
  const Skeleton s{appearance.height_m, appearance.build};
  const float h = s.h;
  const float b = s.build;
  Posed posed;
  posed.rotation = Eigen::AngleAxisf(static_cast<float>(pose.facing), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  const float bob = 0.012f * h * static_cast<float>(pose.stride * std::cos(2.0 * pose.gait_phase));
  posed.origin = Eigen::Vector3f(static_cast<float>(pose.position.x()), static_cast<float>(pose.position.y()), bob);
  posed.forward = posed.rotation.col(0);

  PersonGeometry g;
  g.materials = appearance.materials;
  g.shirt_front = appearance.shirt_front;
  g.ground = pose.position.cast<float>();
  g.shadow_radius = 0.16f * h * b;
  g.parts.reserve(static_cast<size_t>(BodyPart::kCount));
  const float sway = static_cast<float>(pose.sway);
  // Upper-body points lean sideways in proportion to their height above the hips.
  auto lean = [&](Eigen::Vector3f p) {
    p.y() += sway * std::max(0.0f, p.z() - s.hip_z()) / (s.head_z() - s.hip_z());
    return p;
  };

  // Head and hair.
  const Eigen::Vector3f head_local = lean(Eigen::Vector3f(0, 0, s.head_z()));
  const Eigen::Vector3f head = posed.ToWorld(head_local);
  const Eigen::Vector3f hs = s.head_semi();
  g.head_center = head;
  g.parts.push_back(MakeEllipsoid(head, posed.rotation, hs, kSkin, BodyPart::kHead));
  auto head_offset = [&](float fx, float fz) { return posed.ToWorld(head_local + Eigen::Vector3f(fx * hs.x(), 0, fz * hs.z())); };
  switch (appearance.hair_style) {
    case HairStyle::kNone:
      break;
    case HairStyle::kShort:
      g.parts.push_back(MakeEllipsoid(head_offset(-0.22f, 0.12f), posed.rotation, hs.cwiseProduct(Eigen::Vector3f(1.08f, 1.1f, 0.98f)), kHair, BodyPart::kHair));
      break;
    case HairStyle::kLong:
      g.parts.push_back(MakeEllipsoid(head_offset(-0.22f, 0.12f), posed.rotation, hs.cwiseProduct(Eigen::Vector3f(1.1f, 1.14f, 1.0f)), kHair, BodyPart::kHair));
      g.parts.push_back(MakeEllipsoid(head_offset(-0.75f, -1.2f), posed.rotation, hs.cwiseProduct(Eigen::Vector3f(0.55f, 1.05f, 1.3f)), kHair, BodyPart::kHairBack));
      break;
    case HairStyle::kCap:
      g.parts.push_back(MakeEllipsoid(head_offset(0.0f, 0.35f), posed.rotation, hs.cwiseProduct(Eigen::Vector3f(1.08f, 1.1f, 0.72f)), kHair, BodyPart::kHair));
      g.parts.push_back(MakeEllipsoid(head_offset(0.85f, 0.4f), posed.rotation, hs.cwiseProduct(Eigen::Vector3f(0.65f, 0.85f, 0.12f)), kHair, BodyPart::kHairBack));
      break;
  }

  // The nose sticks out of the face: the head's silhouette points the way it faces.
  g.parts.push_back(MakeEllipsoid(posed.ToWorld(head_local + Eigen::Vector3f(0.93f * hs.x(), 0, -0.12f * hs.z())),
                                  posed.rotation, Eigen::Vector3f(0.3f * hs.x(), 0.2f * hs.y(), 0.3f * hs.z()), kSkin,
                                  BodyPart::kNose));

  // Trunk.
  const Eigen::Vector3f trunk(0.065f * h * b, 0.11f * h * b, 0.165f * h);
  g.parts.push_back(MakeEllipsoid(posed.ToWorld(lean(Eigen::Vector3f(0, 0, 0.875f * h))), posed.rotation,
                                  Eigen::Vector3f(0.028f, 0.028f, 0.04f) * h, kSkin, BodyPart::kNeck));
  g.parts.push_back(MakeEllipsoid(posed.ToWorld(lean(Eigen::Vector3f(0, 0, 0.68f * h))), posed.rotation, trunk, kShirt,
                                  BodyPart::kTorso));
  g.parts.push_back(MakeEllipsoid(posed.ToWorld(Eigen::Vector3f(0, 0, 0.535f * h)), posed.rotation,
                                  Eigen::Vector3f(0.062f * h * b, 0.1f * h * b, 0.065f * h), kPants, BodyPart::kPelvis));

  // Arms. Walking swings each arm against the leg on its side; a gesture raises
  // the right arm (wave, point) or both.
  const float stride = static_cast<float>(pose.stride);
  const float gait = static_cast<float>(pose.gait_phase);
  const float gesture = static_cast<float>(pose.gesture);
  const float gesture_phase = static_cast<float>(pose.gesture_phase);
  const uint8_t sleeve = appearance.long_sleeves ? kShirt : kSkin;
  for (int side_index = 0; side_index < 2; ++side_index) {
    const float side = side_index == 0 ? 1.0f : -1.0f;  // left, right
    const float phase = gait + (side_index == 0 ? 0.0f : float(M_PI));
    float swing = 0.05f - 0.4f * stride * std::sin(phase);
    float abduction = 0.08f + 0.03f * b;
    float elbow = 0.35f + 0.2f * stride;  // elbows bend forward, hands in front
    Eigen::Vector3f bend_toward = Eigen::Vector3f::UnitX();
    const bool gesturing = side < 0 || pose.gesture_kind == GestureKind::kBothArms;
    if (gesturing && gesture > 0) {
      switch (pose.gesture_kind) {
        case GestureKind::kWave:
          abduction += gesture * 1.3f;
          elbow = (1.0f - gesture) * elbow + gesture * (1.3f + 0.5f * std::sin(gesture_phase));
          bend_toward = (1.0f - gesture) * Eigen::Vector3f::UnitX() + gesture * Eigen::Vector3f::UnitZ();
          break;
        case GestureKind::kBothArms:
          abduction += gesture * (1.2f + 0.6f * std::sin(gesture_phase));
          elbow = (1.0f - gesture) * elbow + gesture * 0.2f;
          break;
        case GestureKind::kPoint:
          swing = (1.0f - gesture) * swing + gesture * (1.35f + 0.15f * std::sin(gesture_phase));
          elbow *= 1.0f - gesture;
          break;
      }
    }
    const Eigen::Vector3f shoulder = lean(Eigen::Vector3f(0, side * s.shoulder_half_width(), s.shoulder_z()));
    const Eigen::Vector3f upper_dir = Downward(swing, abduction, side);
    const Eigen::Vector3f elbow_joint = shoulder + 0.186f * h * upper_dir;
    const Eigen::Vector3f bend = Perpendicular(upper_dir, bend_toward);
    const Eigen::Vector3f fore_dir = std::cos(elbow) * upper_dir + std::sin(elbow) * bend;
    const Eigen::Vector3f wrist = elbow_joint + 0.146f * h * fore_dir;
    const int offset = side_index;
    g.parts.push_back(Limb(posed, shoulder, elbow_joint, 0.021f * h * b, kShirt, BodyPart(int(BodyPart::kUpperArmLeft) + offset)));
    g.parts.push_back(Limb(posed, elbow_joint, wrist, 0.017f * h * b, sleeve, BodyPart(int(BodyPart::kForearmLeft) + offset)));
    g.parts.push_back(Limb(posed, wrist, wrist + 0.06f * h * fore_dir, 0.016f * h, kSkin, BodyPart(int(BodyPart::kHandLeft) + offset)));

    // Legs.
    const float hip_swing = 0.04f + 0.42f * stride * std::sin(phase);
    // Knees bend forward (the shin swings back), a little even when standing.
    const float knee_flex = 0.08f + stride * 0.8f * std::max(0.0f, std::sin(phase - 0.9f));
    const Eigen::Vector3f hip(0, side * s.hip_half_width(), s.hip_z());
    const Eigen::Vector3f knee = hip + (s.hip_z() - s.knee_z()) * Downward(hip_swing, 0.02f, side);
    const float shin_angle = hip_swing - knee_flex;
    const Eigen::Vector3f ankle = knee + (s.knee_z() - s.ankle_z()) * Downward(shin_angle, 0.0f, side);
    g.parts.push_back(Limb(posed, hip, knee, 0.036f * h * b, kPants, BodyPart(int(BodyPart::kThighLeft) + offset)));
    g.parts.push_back(Limb(posed, knee, ankle, 0.026f * h * b, kPants, BodyPart(int(BodyPart::kShinLeft) + offset)));
    // Feet point forward: the shoe reaches well in front of the ankle, hardly behind it.
    const Eigen::Vector3f foot_center = ankle + Eigen::Vector3f(0.05f * h, 0, -0.015f * h);
    g.parts.push_back(MakeEllipsoid(posed.ToWorld(foot_center), posed.rotation, Eigen::Vector3f(0.075f, 0.033f, 0.022f) * h,
                                    kShoes, BodyPart(int(BodyPart::kFootLeft) + offset)));
  }
  return g;
}

namespace {

Material RandomClothing(Domain domain, Rng& rng) {
  Material m;
  m.albedo = static_cast<float>(rng.Uniform(0.04, 0.95));
  m.albedo2 = static_cast<float>(rng.Uniform(0.04, 0.95));
  const double u = rng.Uniform();
  if (domain == Domain::kSim) {
    m.pattern = u < 0.7 ? Pattern::kPlain : u < 0.85 ? Pattern::kHorizontalStripes : Pattern::kLogo;
  } else {
    m.pattern = u < 0.3    ? Pattern::kPlain
                : u < 0.55 ? Pattern::kHorizontalStripes
                : u < 0.7  ? Pattern::kVerticalStripes
                : u < 0.85 ? Pattern::kChecks
                           : Pattern::kLogo;
  }
  m.frequency = static_cast<float>(m.pattern == Pattern::kVerticalStripes ? rng.Uniform(2.0, 6.0) : rng.Uniform(4.0, 12.0));
  return m;
}

Material Plain(float albedo) { return Material{albedo, albedo, Pattern::kPlain, 1.0f}; }

// A front that stands out from the shirt by at least 0.25 in albedo: an open jacket
// (a wide strip, full height), a placket (narrow), or a chest print (short, high).
ShirtFront RandomShirtFront(float shirt_albedo, Rng& rng) {
  ShirtFront front;
  const double lighter = std::min(0.95, shirt_albedo + 0.25), darker = std::max(0.03, shirt_albedo - 0.25);
  const bool can_be_lighter = shirt_albedo + 0.25 <= 0.95, can_be_darker = shirt_albedo - 0.25 >= 0.03;
  const bool light = can_be_lighter && (!can_be_darker || rng.Bernoulli(0.5));
  front.albedo = static_cast<float>(light ? rng.Uniform(lighter, 0.95) : rng.Uniform(0.03, darker));
  const double kind = rng.Uniform();
  if (kind < 0.4) {
    front.half_width = static_cast<float>(rng.Uniform(0.3, 0.55));  // open jacket
  } else if (kind < 0.7) {
    front.half_width = static_cast<float>(rng.Uniform(0.12, 0.22));  // placket, zip
  } else {
    front.half_width = static_cast<float>(rng.Uniform(0.35, 0.6));   // chest print
    front.z_min = static_cast<float>(rng.Uniform(-0.1, 0.2));
    front.z_max = static_cast<float>(rng.Uniform(0.5, 0.7));
  }
  return front;
}

}  // namespace

Appearance RandomAppearance(Domain domain, Rng& rng) {
  Appearance a;
  a.height_m = static_cast<float>(rng.Uniform(1.5, 1.95));
  a.build = static_cast<float>(rng.Uniform(0.8, 1.3));
  const double hair = rng.Uniform();
  a.hair_style = hair < 0.1 ? HairStyle::kNone : hair < 0.6 ? HairStyle::kShort : hair < 0.9 ? HairStyle::kLong : HairStyle::kCap;
  a.long_sleeves = rng.Bernoulli(0.6);
  a.materials[kSkin] = Plain(static_cast<float>(rng.Uniform(0.15, 0.75)));
  a.materials[kHair] = Plain(static_cast<float>(rng.Uniform(0.03, 0.7)));
  a.materials[kShirt] = RandomClothing(domain, rng);
  a.materials[kPants] = Plain(static_cast<float>(rng.Uniform(0.05, 0.7)));
  if (domain == Domain::kField && rng.Bernoulli(0.2)) a.materials[kPants] = RandomClothing(domain, rng);
  a.materials[kShoes] = Plain(static_cast<float>(rng.Uniform(0.03, 0.9)));
  a.shirt_front = RandomShirtFront(a.materials[kShirt].albedo, rng);
  return a;
}

Appearance FieldSubjectAppearance(int subject) {
  Appearance a;
  switch (subject) {
    case 1:  // tall and slim, short dark hair, dark long-sleeved top, light trousers, white shoes
      a.height_m = 1.88f;
      a.build = 0.9f;
      a.hair_style = HairStyle::kShort;
      a.long_sleeves = true;
      a.materials = {Plain(0.55f), Plain(0.07f), Plain(0.12f), Plain(0.62f), Plain(0.85f)};
      a.shirt_front = {0.7f, 0.35f, -0.9f, 0.75f};  // open dark jacket over a light T-shirt
      break;
    case 2:  // short, long light hair, striped T-shirt, dark trousers
      a.height_m = 1.60f;
      a.build = 0.95f;
      a.hair_style = HairStyle::kLong;
      a.long_sleeves = false;
      a.materials = {Plain(0.65f), Plain(0.55f), Material{0.85f, 0.2f, Pattern::kHorizontalStripes, 7.0f},
                     Plain(0.15f), Plain(0.1f)};
      a.shirt_front = {0.08f, 0.5f, 0.0f, 0.6f};  // a dark print on the chest
      break;
    case 3:  // broad, grey cap, checked shirt, jeans
      a.height_m = 1.74f;
      a.build = 1.25f;
      a.hair_style = HairStyle::kCap;
      a.long_sleeves = true;
      a.materials = {Plain(0.35f), Plain(0.3f), Material{0.55f, 0.22f, Pattern::kChecks, 5.0f}, Plain(0.28f),
                     Plain(0.2f)};
      a.shirt_front = {0.85f, 0.16f, -0.9f, 0.75f};  // an open collar over a white undershirt
      break;
    default:
      throw std::invalid_argument("unknown field subject " + std::to_string(subject) + " (expected 1, 2 or 3)");
  }
  return a;
}

void ScaleClothingContrast(Appearance* appearance, double contrast) {
  if (!(contrast >= 0.0 && contrast <= 2.0)) {
    throw std::invalid_argument("clothing contrast must be in [0, 2], got " + std::to_string(contrast));
  }
  if (contrast == 1.0) return;
  constexpr float kMidGrey = 0.35f;
  const float c = static_cast<float>(contrast);
  auto scale = [&](float& albedo) { albedo = std::clamp(kMidGrey + c * (albedo - kMidGrey), 0.02f, 0.95f); };
  for (PersonMaterial material : {kShirt, kPants, kShoes}) {
    scale(appearance->materials[material].albedo);
    scale(appearance->materials[material].albedo2);
  }
  scale(appearance->shirt_front.albedo);
}

void ScaleShirtFrontContrast(Appearance* appearance, double contrast) {
  if (!(contrast >= 0.0 && contrast <= 1.0)) {
    throw std::invalid_argument("shirt front contrast must be in [0, 1], got " + std::to_string(contrast));
  }
  const float shirt = appearance->materials[kShirt].albedo;
  appearance->shirt_front.albedo = shirt + static_cast<float>(contrast) * (appearance->shirt_front.albedo - shirt);
}

}  // namespace nanotune::sim
