#pragma once
// People: an articulated figure made of ellipsoids (head, hair, neck, torso,
// pelvis, upper arms, forearms, hands, thighs, shins, feet), posed from a few
// joint parameters (gait, gesture, sway), with an appearance (height, build,
// clothing patterns and brightness, hair). The subject frame H of the flight
// labels is centred on the head (see core/data/flight.h).

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "core/sim/domain.h"
#include "core/sim/random.h"

namespace nanotune::sim {

enum class Pattern : uint8_t {
  kPlain,
  kHorizontalStripes,  // stripes in world height, `frequency` cycles per metre
  kVerticalStripes,    // stripes across the part, `frequency` cycles per unit
  kChecks,
  kLogo,               // a patch of albedo2 on the front of the part
  kFace,               // skin with dark eyes (the head)
};

struct Material {
  float albedo = 0.5f;
  float albedo2 = 0.5f;  // the pattern's second colour
  Pattern pattern = Pattern::kPlain;
  float frequency = 10.0f;

  // Albedo at a surface point: `unit` is the point on the part's unit sphere
  // (part frame: x forward, y left, z along the limb), `world` the point itself.
  float AlbedoAt(const Eigen::Vector3f& unit, const Eigen::Vector3f& world) const;
};

enum PersonMaterial : uint8_t { kSkin = 0, kHair, kShirt, kPants, kShoes, kPersonMaterialCount };

enum class BodyPart : uint8_t {
  kHead, kHair, kHairBack, kNeck, kTorso, kPelvis,
  kUpperArmLeft, kUpperArmRight, kForearmLeft, kForearmRight, kHandLeft, kHandRight,
  kThighLeft, kThighRight, kShinLeft, kShinRight, kFootLeft, kFootRight,
  kNose,
  kCount,
};

// x = centre + axes * u for |u| = 1; to_unit = axes^-1.
struct Ellipsoid {
  Eigen::Vector3f center = Eigen::Vector3f::Zero();
  Eigen::Matrix3f axes = Eigen::Matrix3f::Identity();  // columns: the semi-axis vectors
  Eigen::Matrix3f to_unit = Eigen::Matrix3f::Identity();
  uint8_t material = kSkin;
  BodyPart part = BodyPart::kHead;
};

// An ellipsoid with the given semi-axis lengths along the columns of `rotation`.
Ellipsoid MakeEllipsoid(const Eigen::Vector3f& center, const Eigen::Matrix3f& rotation,
                        const Eigen::Vector3f& semi_axes, uint8_t material, BodyPart part);

enum class HairStyle : uint8_t { kNone, kShort, kLong, kCap };
enum class GestureKind : uint8_t { kWave, kBothArms, kPoint };

// What the front of the top shows, unlike its back: an open jacket's inner shirt, a
// zip or button placket, a print on the chest. A strip |unit y| < half_width of the
// torso's front half (unit x > 0) between unit z z_min and z_max has `albedo`; the
// neckline above it shows skin. One of the cues to which way a person faces.
struct ShirtFront {
  float albedo = 0.5f;
  float half_width = 0.4f;
  float z_min = -0.9f, z_max = 0.75f;
};

struct Appearance {
  float height_m = 1.75f;
  float build = 1.0f;  // width and girth scale (0.8 slim .. 1.3 broad)
  HairStyle hair_style = HairStyle::kShort;
  bool long_sleeves = true;
  std::array<Material, kPersonMaterialCount> materials;
  ShirtFront shirt_front;
};

// Everything that changes while the person moves.
struct BodyPose {
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  // ground point between the feet (world)
  double facing = 0.0;        // world yaw of the direction the person looks
  double gait_phase = 0.0;    // radians
  double stride = 0.0;        // 0 standing .. 1 full walking stride
  double gesture_phase = 0.0;
  double gesture = 0.0;       // 0 none .. 1 full gesture
  GestureKind gesture_kind = GestureKind::kWave;
  double sway = 0.0;          // sideways lean of the upper body, metres at the head
};

struct PersonGeometry {
  std::vector<Ellipsoid> parts;
  std::array<Material, kPersonMaterialCount> materials;
  ShirtFront shirt_front;
  Eigen::Vector3f head_center = Eigen::Vector3f::Zero();
  Eigen::Vector2f ground = Eigen::Vector2f::Zero();  // for the blob shadow
  float shadow_radius = 0.3f;
};

// Albedo of the torso at a point of its unit sphere (x forward): the neckline's skin,
// the shirt's front strip, else the shirt's material.
float TorsoAlbedoAt(const PersonGeometry& person, const Eigen::Vector3f& unit, const Eigen::Vector3f& world);

// The head centre (origin of H) of a posed person, in world coordinates.
Eigen::Vector3d HeadCenter(const Appearance& appearance, const BodyPose& pose);
PersonGeometry PoseBody(const Appearance& appearance, const BodyPose& pose);

// A random person. Sim people wear mostly flat colours; field people more varied
// patterns (the field set's appearance differs from pretraining's).
Appearance RandomAppearance(Domain domain, Rng& rng);
// The three field subjects (1, 2, 3): fixed, distinct appearances.
Appearance FieldSubjectAppearance(int subject);

// Scales the clothes' (shirt, its front, trousers, shoes) albedos about a mid grey
// (0.35) by `contrast` (1: unchanged); throws std::invalid_argument outside [0, 2].
void ScaleClothingContrast(Appearance* appearance, double contrast);
// Moves the top's front albedo towards the top's own by 1 - `contrast` (0: a plain
// top); throws std::invalid_argument outside [0, 1].
void ScaleShirtFrontContrast(Appearance* appearance, double contrast);

}  // namespace nanotune::sim
