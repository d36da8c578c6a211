#pragma once
// How the subject and the drone move. The subject runs a small behaviour machine
// (stand, turn, walk, gesture) whose mix and pace make a motion style; the drone
// follows the subject's face or swings round it at about 1 to 2.5 m like Frontnet's follower,
// with the lag, overshoot and small unsteady motions of a nano-drone.
// Both are stepped at a fixed rate (core/sim/simulator.cc uses 100 Hz).

#include <cstdint>

#include <Eigen/Core>

#include "core/sim/person.h"
#include "core/sim/random.h"

namespace nanotune::sim {

struct MotionStyle {
  // Relative frequencies of the behaviours.
  double stand_weight = 1.0;
  double turn_weight = 1.0;
  double walk_weight = 1.0;
  double gesture_weight = 0.5;
  double stand_min_s = 1.0, stand_max_s = 4.0;
  double gesture_min_s = 1.5, gesture_max_s = 4.0;
  double walk_speed_min = 0.5, walk_speed_max = 1.2;  // m/s
  double turn_rate = 1.2;                             // rad/s when turning on the spot
  double gesture_rate = 6.0;                          // rad/s of the gesture's oscillation
  GestureKind gesture_kind = GestureKind::kWave;
  double sway = 0.01;                                 // sideways sway amplitude while standing, m
};

MotionStyle RandomMotionStyle(Rng& rng);
// The field subjects: 1 walks a lot and briskly, 2 turns and gestures on the spot,
// 3 moves slowly and pauses long.
MotionStyle FieldSubjectStyle(int subject);

class SubjectMotion {
 public:
  // The subject stays inside [area_min, area_max] (ground x, y).
  SubjectMotion(const MotionStyle& style, const Eigen::Vector2d& area_min, const Eigen::Vector2d& area_max,
                uint64_t seed);

  void Step(double dt);
  // The operator's hold: stand for `seconds`, turned to face `look_at` (ground x, y).
  void HoldFacing(double seconds, const Eigen::Vector2d& look_at);
  const BodyPose& pose() const { return pose_; }
  const Eigen::Vector2d& velocity() const { return velocity_; }

 private:
  enum class Behaviour { kStand, kTurn, kWalk, kGesture };
  void StartNextBehaviour();

  MotionStyle style_;
  Eigen::Vector2d area_min_, area_max_;
  Rng rng_;
  BodyPose pose_;
  Eigen::Vector2d velocity_ = Eigen::Vector2d::Zero();
  Behaviour behaviour_ = Behaviour::kStand;
  double time_left_ = 0.0;
  double target_heading_ = 0.0;
  Eigen::Vector2d target_ = Eigen::Vector2d::Zero();
  Eigen::Vector2d turn_drift_ = Eigen::Vector2d::Zero();  // stepping while turning, m/s
  double walk_speed_ = 0.0;
  double speed_ = 0.0;
  double sway_phase_ = 0.0;
};

struct DroneState {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  Eigen::Vector3d acceleration = Eigen::Vector3d::Zero();
  double yaw = 0.0;
  double yaw_rate = 0.0;
  double pitch = 0.0;  // nose down > 0 (camera tilt that the 4-DOF labels do not include)
  double roll = 0.0;
};

class DroneFollower {
 public:
  // The drone stays inside [area_min, area_max] (x, y); it starts in front of the
  // subject's head.
  DroneFollower(const Eigen::Vector2d& area_min, const Eigen::Vector2d& area_max, const Eigen::Vector3d& head,
                double facing, uint64_t seed);

  void Step(double dt, const Eigen::Vector3d& head, double facing);
  // The operator's hold: for `seconds`, hover `distance` in front of the subject's face
  // at `altitude` and point straight at it (the follower's yaw error decays), so the
  // subject's pose in the drone frame is the one the operator states.
  void HoldInFront(double seconds, double distance, double altitude, const Eigen::Vector3d& head);
  const DroneState& state() const { return state_; }

 private:
  enum class Mode { kFront, kSweep, kHold };
  void StartNextMode(const Eigen::Vector3d& head);

  Eigen::Vector2d area_min_, area_max_;
  Rng rng_;
  DroneState state_;
  Mode mode_ = Mode::kFront;
  bool holding_ = false;  // HoldInFront's stretch (mode kFront)
  double time_left_ = 0.0;
  double bearing_ = 0.0;  // world angle from the subject to the drone's set point
  double sweep_amplitude_ = 0.0;  // rad either side of the subject's face
  double sweep_rate_ = 0.0;       // rad/s of the sweep's phase
  double sweep_phase_ = 0.0;
  double distance_ = 1.5;
  double altitude_ = 1.4;
  double yaw_offset_ = 0.0;  // slow error of the yaw controller (the person off-centre)
  Eigen::Vector3d disturbance_ = Eigen::Vector3d::Zero();  // gusts, vibration (acceleration)
  double pitch_noise_ = 0.0, roll_noise_ = 0.0;
};

}  // namespace nanotune::sim
