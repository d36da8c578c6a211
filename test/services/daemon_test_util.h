#pragma once
// A memq:// bus shared by a test and an in-process daemon: publishing flight samples
// the way a log replays them, and collecting the daemon's poses and answers.

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <lcm/lcm-cpp.hpp>
#include <unistd.h>

#include "core/data/flight.h"
#include "core/sim/simulator.h"
#include "services/daemon.h"

namespace nanotune::services::testing {

inline std::string ShippedModel() { return std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx"; }

inline std::string FreshDir(const std::string& name) {
  const std::string dir = ::testing::TempDir() + "/nanotune_daemon_" + name + "_" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

inline data::Flight ShortFlight(sim::Domain domain, double seconds, uint64_t seed, int64_t start_utime,
                                int subject = 0, std::optional<uint64_t> room_seed = std::nullopt) {
  sim::FlightSpec spec;
  spec.room_seed = room_seed;
  spec.domain = domain;
  spec.duration_s = seconds;
  spec.rate_hz = 4.0;
  spec.seed = seed;
  spec.subject = subject;
  spec.start_utime = start_utime;
  return sim::SimulateFlight(spec);
}

// Listens on the pose and status channels (its callbacks run on the daemon's handle thread).
class Listener {
 public:
  explicit Listener(lcm::LCM& lcm) {
    lcm.subscribe("NANOTUNE_POSE", &Listener::OnPose, this);
    lcm.subscribe("NANOTUNE_STATUS", &Listener::OnStatus, this);
    lcm.subscribe("NANOTUNE_ANSWER", &Listener::OnAnswer, this);
  }
  void OnAnswer(const lcm::ReceiveBuffer* b, const std::string&) {
    RejectCause cause;
    auto answer = DecodeChecked<nanotune_msgs::daemon_answer_t>(b->data, static_cast<int>(b->data_size), &cause);
    ASSERT_TRUE(answer);
    std::lock_guard lock(mutex_);
    signed_answers_[answer->nonce].push_back(*answer);
    changed_.notify_all();
  }
  void OnPose(const lcm::ReceiveBuffer* b, const std::string&) {
    RejectCause cause;
    auto pose = DecodeChecked<nanotune_msgs::pose_estimate_t>(b->data, static_cast<int>(b->data_size), &cause);
    ASSERT_TRUE(pose);
    std::lock_guard lock(mutex_);
    poses_.push_back(*pose);
    changed_.notify_all();
  }
  void OnStatus(const lcm::ReceiveBuffer* b, const std::string&) {
    RejectCause cause;
    auto status = DecodeChecked<nanotune_msgs::daemon_status_t>(b->data, static_cast<int>(b->data_size), &cause);
    ASSERT_TRUE(status);
    std::lock_guard lock(mutex_);
    last_status_ = *status;
    if (!status->answer_nonce.empty()) answers_[status->answer_nonce].push_back(*status);
    changed_.notify_all();
  }
  bool WaitPoses(size_t n, double timeout_s = 30.0) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] { return poses_.size() >= n; });
  }
  // The final answer (not "accepted") to a command, or nullopt on timeout.
  std::optional<nanotune_msgs::daemon_status_t> WaitAnswer(const std::string& nonce, double timeout_s = 60.0) {
    std::unique_lock lock(mutex_);
    std::optional<nanotune_msgs::daemon_status_t> out;
    changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
      for (const auto& s : answers_[nonce]) {
        if (s.answer_state != "accepted") out = s;
      }
      return out.has_value();
    });
    return out;
  }
  std::vector<nanotune_msgs::daemon_status_t> Answers(const std::string& nonce) {
    std::lock_guard lock(mutex_);
    return answers_[nonce];
  }
  // Waits until `n` daemon_answer_t messages arrived under `nonce`.
  bool WaitSignedAnswers(const std::string& nonce, size_t n, double timeout_s = 30.0) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s),
                             [&] { return signed_answers_[nonce].size() >= n; });
  }
  // The daemon_answer_t messages under a nonce, in arrival order.
  std::vector<nanotune_msgs::daemon_answer_t> SignedAnswers(const std::string& nonce) {
    std::lock_guard lock(mutex_);
    return signed_answers_[nonce];
  }
  std::vector<nanotune_msgs::pose_estimate_t> poses() {
    std::lock_guard lock(mutex_);
    return poses_;
  }
  nanotune_msgs::daemon_status_t last_status() {
    std::lock_guard lock(mutex_);
    return last_status_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<nanotune_msgs::pose_estimate_t> poses_;
  std::map<std::string, std::vector<nanotune_msgs::daemon_status_t>> answers_;
  std::map<std::string, std::vector<nanotune_msgs::daemon_answer_t>> signed_answers_;
  nanotune_msgs::daemon_status_t last_status_{};
};

// Publishes a sample's events in a log's order: frame, odometry, drone and subject mocap.
inline void PublishSample(lcm::LCM& lcm, const data::Sample& sample, int64_t seq) {
  nanotune_msgs::image_t frame = data::FrameMessage(sample.image, sample.utime, seq);
  lcm.publish("NANOTUNE_CAMERA", &frame);
  nanotune_msgs::odometry_t odometry = data::OdometryMessage(sample.utime, sample.odometry);
  lcm.publish("NANOTUNE_ODOMETRY", &odometry);
  if (sample.drone_truth) {
    nanotune_msgs::mocap_pose_t m = data::MocapMessage(sample.utime, "drone", *sample.drone_truth);
    lcm.publish("NANOTUNE_MOCAP_DRONE", &m);
  }
  if (sample.subject_truth) {
    nanotune_msgs::mocap_pose_t m = data::MocapMessage(sample.utime, "subject", *sample.subject_truth);
    lcm.publish("NANOTUNE_MOCAP_SUBJECT", &m);
  }
}

// Replays a flight, waiting for each frame's pose before the next (so none is dropped).
inline void Replay(lcm::LCM& lcm, Listener& listener, const data::Flight& flight) {
  const size_t before = listener.poses().size();
  for (size_t k = 0; k < flight.samples.size(); ++k) {
    PublishSample(lcm, flight.samples[k], static_cast<int64_t>(k));
    ASSERT_TRUE(listener.WaitPoses(before + k + 1)) << "no pose for frame " << k;
  }
}

inline nanotune_msgs::daemon_command_t MakeCommand(const std::string& name, const std::string& args,
                                                    const std::string& key = "") {
  nanotune_msgs::daemon_command_t command{};
  command.utime = WallClockUs();
  command.nonce = RandomNonce();
  command.command = name;
  command.args_json = args;
  if (!key.empty()) SignCommand(command, key);
  return command;
}

inline DaemonOptions InsecureOptions(const std::string& state_dir) {
  DaemonOptions options;
  options.model_path = ShippedModel();
  options.state_dir = state_dir;
  options.insecure_commands = true;
  options.frame_queue = 64;
  options.threads = 2;
  return options;
}

}  // namespace nanotune::services::testing
