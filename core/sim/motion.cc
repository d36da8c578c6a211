#include "core/sim/motion.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "core/geometry/pose4.h"

namespace nanotune::sim {

namespace {

constexpr double kGravity = 9.81;

// One step of an Ornstein-Uhlenbeck process with stationary deviation `sigma`.
double OrnsteinUhlenbeck(double value, double sigma, double tau, double dt, Rng& rng) {
  return value - value * dt / tau + sigma * std::sqrt(2.0 * dt / tau) * rng.Normal();
}

double Approach(double value, double target, double max_step) {
  return value + std::clamp(target - value, -max_step, max_step);
}

Eigen::Vector2d Clamp(const Eigen::Vector2d& p, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
  return p.cwiseMax(lo).cwiseMin(hi);
}

}  // namespace

MotionStyle RandomMotionStyle(Rng& rng) {
  MotionStyle s;
  s.stand_weight = rng.Uniform(0.3, 1.5);
  s.turn_weight = rng.Uniform(0.3, 1.5);
  s.walk_weight = rng.Uniform(0.3, 1.5);
  s.gesture_weight = rng.Uniform(0.1, 1.0);
  s.stand_min_s = rng.Uniform(0.8, 2.0);
  s.stand_max_s = s.stand_min_s + rng.Uniform(1.0, 5.0);
  s.walk_speed_min = rng.Uniform(0.4, 0.8);
  s.walk_speed_max = s.walk_speed_min + rng.Uniform(0.1, 0.6);
  s.turn_rate = rng.Uniform(0.6, 2.0);
  s.gesture_rate = rng.Uniform(3.0, 9.0);
  s.gesture_kind = static_cast<GestureKind>(rng.UniformInt(0, 2));
  s.sway = rng.Uniform(0.0, 0.02);
  return s;
}

MotionStyle FieldSubjectStyle(int subject) {
  MotionStyle s;
  switch (subject) {
    case 1:  // a brisk walker: long walks, quick turns, pauses, rarely gestures
      // Pauses long and frequent enough that a 128 s segment holds the 128 still
      // frames of the paper's t(s32) + sc(s128) setup, as the real flights did.
      s.stand_weight = 1.1;
      s.turn_weight = 0.6;
      s.walk_weight = 1.6;
      s.gesture_weight = 0.15;
      s.stand_min_s = 1.5;
      s.stand_max_s = 4.0;
      s.walk_speed_min = 0.9;
      s.walk_speed_max = 1.3;
      s.turn_rate = 2.0;
      s.gesture_kind = GestureKind::kPoint;
      s.sway = 0.005;
      break;
    case 2:  // stays about one spot: turns a lot, waves both arms, short slow walks
      s.stand_weight = 1.2;
      s.turn_weight = 1.5;
      s.walk_weight = 0.9;
      s.gesture_weight = 0.8;
      s.stand_min_s = 1.0;
      s.stand_max_s = 3.0;
      s.gesture_min_s = 2.0;
      s.gesture_max_s = 5.0;
      s.walk_speed_min = 0.4;
      s.walk_speed_max = 0.7;
      s.turn_rate = 0.9;
      s.gesture_rate = 7.0;
      s.gesture_kind = GestureKind::kBothArms;
      s.sway = 0.015;
      break;
    case 3:  // slow and calm: long still pauses, slow walks, an occasional wave
      s.stand_weight = 1.4;
      s.turn_weight = 0.7;
      s.walk_weight = 1.2;
      s.gesture_weight = 0.4;
      s.stand_min_s = 2.0;
      s.stand_max_s = 6.0;
      s.walk_speed_min = 0.35;
      s.walk_speed_max = 0.6;
      s.turn_rate = 0.6;
      s.gesture_rate = 4.0;
      s.gesture_kind = GestureKind::kWave;
      s.sway = 0.02;
      break;
    default:
      throw std::invalid_argument("unknown field subject " + std::to_string(subject) + " (expected 1, 2 or 3)");
  }
  return s;
}

SubjectMotion::SubjectMotion(const MotionStyle& style, const Eigen::Vector2d& area_min,
                             const Eigen::Vector2d& area_max, uint64_t seed)
    : style_(style), area_min_(area_min), area_max_(area_max), rng_(seed) {
  pose_.position = Eigen::Vector2d(rng_.Uniform(area_min.x(), area_max.x()), rng_.Uniform(area_min.y(), area_max.y()));
  pose_.facing = rng_.Uniform(-M_PI, M_PI);
  pose_.gesture_kind = style.gesture_kind;
  sway_phase_ = rng_.Uniform(0.0, 2.0 * M_PI);
  behaviour_ = Behaviour::kStand;
  time_left_ = rng_.Uniform(style.stand_min_s, style.stand_max_s);
}

void SubjectMotion::HoldFacing(double seconds, const Eigen::Vector2d& look_at) {
  behaviour_ = Behaviour::kStand;
  time_left_ = seconds;
  const Eigen::Vector2d to = look_at - pose_.position;
  pose_.facing = std::atan2(to.y(), to.x());
}

void SubjectMotion::StartNextBehaviour() {
  const double weights[] = {style_.stand_weight, style_.turn_weight, style_.walk_weight, style_.gesture_weight};
  double total = 0.0;
  for (double w : weights) total += w;
  double pick = rng_.Uniform(0.0, total);
  int choice = 0;
  while (choice < 3 && pick >= weights[choice]) pick -= weights[choice++];
  behaviour_ = static_cast<Behaviour>(choice);
  switch (behaviour_) {
    case Behaviour::kStand:
      time_left_ = rng_.Uniform(style_.stand_min_s, style_.stand_max_s);
      break;
    case Behaviour::kTurn: {
      const double turn = rng_.Uniform(M_PI / 6, M_PI) * (rng_.Bernoulli(0.5) ? 1.0 : -1.0);
      target_heading_ = pose_.facing + turn;
      time_left_ = std::abs(turn) / style_.turn_rate + 0.3;
      {
        const double direction = rng_.Uniform(-M_PI, M_PI);
        const double speed = rng_.Uniform(0.1, 0.25);
        turn_drift_ = speed * Eigen::Vector2d(std::cos(direction), std::sin(direction));
      }
      break;
    }
    case Behaviour::kWalk: {
      // A target at least 0.8 m away (or as far as the area allows).
      for (int attempt = 0; attempt < 10; ++attempt) {
        target_ = Eigen::Vector2d(rng_.Uniform(area_min_.x(), area_max_.x()), rng_.Uniform(area_min_.y(), area_max_.y()));
        if ((target_ - pose_.position).norm() > 0.8) break;
      }
      walk_speed_ = rng_.Uniform(style_.walk_speed_min, style_.walk_speed_max);
      time_left_ = 30.0;  // ends on arrival
      break;
    }
    case Behaviour::kGesture:
      time_left_ = rng_.Uniform(style_.gesture_min_s, style_.gesture_max_s);
      break;
  }
}

void SubjectMotion::Step(double dt) {
  const Eigen::Vector2d position_before = pose_.position;
  time_left_ -= dt;
  double target_speed = 0.0;
  double target_gesture = 0.0;
  double step_in_place = 0.0;
  switch (behaviour_) {
    case Behaviour::kStand:
      break;
    case Behaviour::kTurn: {
      const double error = geometry::WrapAngle(target_heading_ - pose_.facing);
      pose_.facing += std::clamp(error, -style_.turn_rate * dt, style_.turn_rate * dt);
      step_in_place = std::abs(error) > 0.05 ? 0.15 : 0.0;
      // People turn by stepping, so the body drifts a little while it turns.
      if (step_in_place > 0) {
        pose_.position = Clamp(pose_.position + turn_drift_ * dt, area_min_, area_max_);
      }
      if (std::abs(error) < 0.01) time_left_ = std::min(time_left_, 0.0);
      break;
    }
    case Behaviour::kWalk: {
      const Eigen::Vector2d to_target = target_ - pose_.position;
      const double distance = to_target.norm();
      const double heading_error = geometry::WrapAngle(std::atan2(to_target.y(), to_target.x()) - pose_.facing);
      pose_.facing += std::clamp(heading_error, -2.5 * dt, 2.5 * dt);
      // Walk once roughly facing the target; slow down on arrival.
      target_speed = std::cos(heading_error) > 0.7 ? std::min(walk_speed_, 1.2 * distance) : 0.0;
      if (distance < 0.15) time_left_ = 0.0;
      break;
    }
    case Behaviour::kGesture:
      target_gesture = 1.0;
      break;
  }
  pose_.facing = geometry::WrapAngle(pose_.facing);
  speed_ = Approach(speed_, target_speed, 1.5 * dt);  // 1.5 m/s^2
  const Eigen::Vector2d forward(std::cos(pose_.facing), std::sin(pose_.facing));
  pose_.position = Clamp(pose_.position + speed_ * forward * dt, area_min_, area_max_);
  velocity_ = (pose_.position - position_before) / dt;

  // Gait: one cycle per ~0.8 body heights travelled; stride grows with speed.
  const double stride = std::max(std::min(speed_ / 1.2, 1.0), step_in_place);
  pose_.stride = Approach(pose_.stride, stride, 3.0 * dt);
  const double cadence = std::max(speed_ / 1.4, pose_.stride > 0.01 ? 0.6 : 0.0);  // cycles per second
  pose_.gait_phase = std::fmod(pose_.gait_phase + 2.0 * M_PI * cadence * dt, 2.0 * M_PI);
  if (pose_.stride < 0.01) pose_.gait_phase = Approach(pose_.gait_phase, pose_.gait_phase < M_PI ? 0.0 : 2.0 * M_PI, 4.0 * dt);
  pose_.gesture = Approach(pose_.gesture, target_gesture, 2.5 * dt);
  pose_.gesture_phase = std::fmod(pose_.gesture_phase + style_.gesture_rate * dt, 2.0 * M_PI);
  sway_phase_ += 2.0 * M_PI * 0.25 * dt;
  pose_.sway = style_.sway * std::sin(sway_phase_) * (1.0 - pose_.stride);

  if (time_left_ <= 0.0) StartNextBehaviour();
}

DroneFollower::DroneFollower(const Eigen::Vector2d& area_min, const Eigen::Vector2d& area_max,
                             const Eigen::Vector3d& head, double facing, uint64_t seed)
    : area_min_(area_min), area_max_(area_max), rng_(seed) {
  bearing_ = facing;
  const Eigen::Vector2d start = head.head<2>() + distance_ * Eigen::Vector2d(std::cos(bearing_), std::sin(bearing_));
  state_.position << Clamp(start, area_min_, area_max_), altitude_;
  state_.yaw = std::atan2(head.y() - state_.position.y(), head.x() - state_.position.x());
  StartNextMode(head);
}

void DroneFollower::HoldInFront(double seconds, double distance, double altitude, const Eigen::Vector3d& head) {
  mode_ = Mode::kFront;
  holding_ = true;
  time_left_ = seconds;
  distance_ = distance;
  altitude_ = altitude;
  bearing_ = std::atan2(state_.position.y() - head.y(), state_.position.x() - head.x());
}

void DroneFollower::StartNextMode(const Eigen::Vector3d& head) {
  holding_ = false;
  const double u = rng_.Uniform();
  // Frontnet's follower keeps in front of the face, so real flights see the
  // subject mostly from the front; back views come from the subject turning
  // away (hold) and from the pilot swinging round the subject (sweep).
  mode_ = u < 0.6 ? Mode::kFront : u < 0.85 ? Mode::kSweep : Mode::kHold;
  time_left_ = rng_.Uniform(3.0, 10.0);
  sweep_amplitude_ = rng_.Uniform(0.4, 1.8);
  sweep_rate_ = rng_.Uniform(0.25, 0.6) * (rng_.Bernoulli(0.5) ? 1.0 : -1.0);
  sweep_phase_ = 0.0;
  // Frontnet's follower keeps ~1.5 m and ~1.4 m altitude; the pilot also flies
  // closer, farther, higher and lower.
  distance_ = rng_.Bernoulli(0.4) ? rng_.Uniform(1.35, 1.65) : rng_.Uniform(0.9, 2.6);
  altitude_ = rng_.Bernoulli(0.4) ? rng_.Uniform(1.3, 1.5) : rng_.Uniform(0.8, 2.1);
  if (mode_ == Mode::kHold) {
    bearing_ = std::atan2(state_.position.y() - head.y(), state_.position.x() - head.x());
  }
}

void DroneFollower::Step(double dt, const Eigen::Vector3d& head, double facing) {
  time_left_ -= dt;
  if (time_left_ <= 0.0) StartNextMode(head);
  switch (mode_) {
    case Mode::kFront:
      bearing_ += std::clamp(geometry::WrapAngle(facing - bearing_), -1.5 * dt, 1.5 * dt);
      break;
    case Mode::kSweep: {
      sweep_phase_ += sweep_rate_ * dt;
      const double target = facing + sweep_amplitude_ * std::sin(sweep_phase_);
      bearing_ += std::clamp(geometry::WrapAngle(target - bearing_), -1.0 * dt, 1.0 * dt);
      break;
    }
    case Mode::kHold:
      break;
  }
  bearing_ = geometry::WrapAngle(bearing_);
  const Eigen::Vector2d set_xy =
      Clamp(head.head<2>() + distance_ * Eigen::Vector2d(std::cos(bearing_), std::sin(bearing_)), area_min_, area_max_);
  const Eigen::Vector3d set_point(set_xy.x(), set_xy.y(), altitude_);

  // A damped position controller, acceleration- and speed-limited like a
  // Crazyflie (2 m/s), with gusts and vibration as an OU acceleration noise.
  for (int axis = 0; axis < 3; ++axis) disturbance_[axis] = OrnsteinUhlenbeck(disturbance_[axis], 0.35, 0.3, dt, rng_);
  Eigen::Vector3d acceleration = 2.0 * (set_point - state_.position) - 2.4 * state_.velocity + disturbance_;
  // Keep clear of the person: the follower backs off when closer than 1 m (a
  // subject walking at the drone would otherwise walk into it).
  const Eigen::Vector2d away = state_.position.head<2>() - head.head<2>();
  const double clearance = away.norm();
  if (clearance < 1.0 && clearance > 1e-6) acceleration.head<2>() += 6.0 * (1.0 - clearance) * away / clearance;
  const double horizontal = acceleration.head<2>().norm();
  if (horizontal > 4.0) acceleration.head<2>() *= 4.0 / horizontal;
  acceleration.z() = std::clamp(acceleration.z(), -2.0, 2.0);
  state_.velocity += acceleration * dt;
  const double speed = state_.velocity.head<2>().norm();
  if (speed > 2.0) state_.velocity.head<2>() *= 2.0 / speed;
  state_.velocity.z() = std::clamp(state_.velocity.z(), -1.0, 1.0);
  const Eigen::Vector3d before = state_.position;
  state_.position += state_.velocity * dt;
  state_.position.head<2>() = Clamp(state_.position.head<2>(), area_min_, area_max_);
  state_.position.z() = std::clamp(state_.position.z(), 0.5, 2.4);
  state_.velocity = (state_.position - before) / dt;
  state_.acceleration = acceleration;

  // Yaw: point at the head, with a slowly wandering error (the person is not
  // always centred) and a little jitter.
  yaw_offset_ = OrnsteinUhlenbeck(yaw_offset_, 0.3, 2.5, dt, rng_);
  if (holding_) yaw_offset_ *= std::exp(-dt / 0.5);
  const double bearing_to_head = std::atan2(head.y() - state_.position.y(), head.x() - state_.position.x());
  const double yaw_error = geometry::WrapAngle(bearing_to_head + yaw_offset_ - state_.yaw);
  state_.yaw_rate = std::clamp(3.0 * yaw_error, -2.5, 2.5);
  state_.yaw = geometry::WrapAngle(state_.yaw + state_.yaw_rate * dt);

  // Attitude follows the horizontal acceleration (in the drone's frame).
  const double c = std::cos(state_.yaw), s = std::sin(state_.yaw);
  const double forward = c * acceleration.x() + s * acceleration.y();
  const double left = -s * acceleration.x() + c * acceleration.y();
  pitch_noise_ = OrnsteinUhlenbeck(pitch_noise_, 0.015, 0.2, dt, rng_);
  roll_noise_ = OrnsteinUhlenbeck(roll_noise_, 0.015, 0.2, dt, rng_);
  state_.pitch = std::clamp(std::atan(forward / kGravity) + pitch_noise_, -0.25, 0.25);
  state_.roll = std::clamp(-std::atan(left / kGravity) + roll_noise_, -0.25, 0.25);
}

}  // namespace nanotune::sim
