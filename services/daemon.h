#pragma once
// `nanotune daemon`: the LCM service on the ground laptop (docs/daemon.md). Frames
// and odometry in, a pose for every accepted frame out at once, status at least once
// a second and on every change, commands authenticated and answered on the status
// channel. This class wires the parts together: message intake (message_intake.h),
// inference (inference.h), the sample assembler and collection (collector.h), the
// fine-tune worker (finetune_worker.h), the model store (model_store.h), command
// authentication (command_auth.h) and health (health_monitor.h).
//
// Threads: the LCM handle loop (intake, commands), inference, status, I/O (collection
// writes, exports), and the fine-tune worker when a job runs. The LCM instance is the caller's (so that a
// test can share one memq:// instance with the daemon); the daemon's handle loop is
// the only one calling handle() on it.

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <lcm/lcm-cpp.hpp>

#include "services/collector.h"
#include "services/bounded_queue.h"
#include "services/command_auth.h"
#include "services/finetune_worker.h"
#include "services/health_monitor.h"
#include "services/inference.h"
#include "services/message_intake.h"
#include "services/model_store.h"
#include "services/sample_assembler.h"

namespace nanotune::services {

struct DaemonChannels {
  std::string camera = "NANOTUNE_CAMERA";
  std::string odometry = "NANOTUNE_ODOMETRY";
  std::string drone_mocap = "NANOTUNE_MOCAP_DRONE";
  std::string subject_mocap = "NANOTUNE_MOCAP_SUBJECT";
  std::string pose = "NANOTUNE_POSE";
  std::string status = "NANOTUNE_STATUS";
  std::string command = "NANOTUNE_COMMAND";
  std::string answer = "NANOTUNE_ANSWER";  // daemon_answer_t out, signed under the key
};

struct DaemonOptions {
  std::string model_path;  // the model to start from when the state dir has no good one
  std::string state_dir;
  std::string key_file;    // empty: no key
  bool insecure_commands = false;
  // Fine-tune threads; 0: the cores inference does not use (at least 1). Two training
  // threads on a 2-core laptop push the p99 frame-to-pose latency to ~4 ms, one keeps
  // it under 2 ms (docs/daemon.md).
  int threads = 0;
  DaemonChannels channels;
  // From DIR/daemon.json when present (docs/daemon.md), else these defaults.
  int inference_threads = 1;
  // Frames waiting for inference: 4 (83 ms at 48 Hz) absorbs a burst that a scheduler
  // or network hiccup delivers at once (the soak on a quiet 2-core VM met an 82 ms one
  // with 2 and dropped a frame); in steady state a frame takes 0.4 ms and none waits.
  int frame_queue = 4;
  int64_t command_window_us = 30'000'000;
  size_t max_nonces = 1024;              // command nonces remembered (DIR/nonces.json)
  double max_collect_duration_s = 3600;  // a longer `collect` is refused
  double min_free_disk_mb = 256;         // `collect` refused below, and stopped when reached
  double status_period_s = 1.0;
  HealthOptions health;
  bool auto_collect = false;  // start a collection when the alarm rises
  CollectOptions auto_collect_options;
  // A tcpq relay that went away: how long the daemon waits for it to come back
  // (LCM connects again when the daemon publishes) before the bus counts as lost.
  double bus_reconnect_s = 30;
  // Called (on the LCM thread) when the bus is lost. The daemon then handles no more
  // messages; `nanotune daemon` stops and exits with kExitBusLost.
  std::function<void()> on_bus_lost;
};

// `nanotune daemon`'s exit status when its LCM bus went away (EX_TEMPFAIL): a service
// manager restarts it (Restart=on-failure); nothing stored is lost.
inline constexpr int kExitBusLost = 75;

// Reads the optional settings file into `options`; throws std::invalid_argument
// naming the file and key for an unknown key or a bad value.
void ReadDaemonSettings(const std::string& path, DaemonOptions* options);

class Daemon {
 public:
  // Opens the state dir, recovers interrupted collections, loads the last good model
  // (or imports model_path), loads the key. Throws std::runtime_error /
  // std::invalid_argument naming the problem (a key file others can read, neither a
  // key file nor insecure_commands, no usable model).
  Daemon(DaemonOptions options, lcm::LCM* lcm);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // Starts the threads; Stop() ends them and completes a running collection's log
  // (a running fine-tune is abandoned: FineTuneWorker::Abandon).
  void Start();
  void Stop();

  std::string live_model_id() const;
  const RejectCounter& rejects() const { return rejects_; }
  HealthReading health() const { return health_.Reading(); }
  std::vector<std::string> store_problems() const { return store_.Problems(); }
  int64_t poses_out() const { return poses_out_.load(); }
  int64_t frames_in() const { return frames_in_.load(); }
  // True once the LCM bus went away (DaemonOptions::on_bus_lost).
  bool bus_lost() const { return bus_lost_.load(); }

  // The fine-tune threads: options.threads, or the cores inference does not use (at
  // least 1) when it is 0.
  int FineTuneThreads() const;

 private:
  struct Answer {
    std::string nonce, command, state, message;
    nlohmann::json payload = nlohmann::json::object();
  };
  void OnCamera(const lcm::ReceiveBuffer* buffer, const std::string& channel);
  void OnOdometry(const lcm::ReceiveBuffer* buffer, const std::string& channel);
  void OnMocap(const lcm::ReceiveBuffer* buffer, const std::string& channel);
  void OnCommand(const lcm::ReceiveBuffer* buffer, const std::string& channel);
  void OnSample(const data::Sample& sample);
  // On the I/O thread: offers a sample to the collection it was taken for.
  void WriteSample(const data::Sample& sample, int64_t generation);
  void RunIoThread();
  void OnPose(const PoseResult& pose);
  void OnFineTuneDone(const FineTuneOutcome& outcome, const std::string& nonce, const std::string& base_id,
                      bool swap);

  void RunCommand(const nanotune_msgs::daemon_command_t& command);
  void StartCollection(const CollectOptions& options, const std::string& nonce);
  void MakeLive(const StoredModel& model);

  void PublishStatus(const std::optional<Answer>& answer);
  void PublishAnswer(const Answer& answer, const std::string& model_id);
  // Passes a message's utime through the channel's guard; counts a refusal.
  bool InOrder(TimeOrderGuard& guard, int64_t utime, const std::string& channel);
  // DIR/exports/NAME or DIR/collections/NAME for a command's `name`; throws
  // std::invalid_argument naming it when it is not a plain file name.
  std::string ConfinedPath(const std::string& folder, const std::string& argument, const std::string& name) const;
  void Reply(const nanotune_msgs::daemon_command_t& command, const std::string& state, const std::string& message,
             nlohmann::json payload = nlohmann::json::object());
  nlohmann::json StatusJson() const;
  std::string StateName() const;
  void RequestStatus();

  DaemonOptions options_;
  lcm::LCM* lcm_;
  ModelStore store_;
  RejectCounter rejects_;
  std::unique_ptr<CommandVerifier> verifier_;
  HealthMonitor health_;
  SampleAssembler assembler_;
  TimeOrderGuard camera_time_, odometry_time_, drone_time_, subject_time_;
  std::unique_ptr<InferenceWorker> inference_;
  FineTuneWorker finetune_;

  mutable std::mutex state_mutex_;  // collector_, candidate_, collect_nonce_
  std::unique_ptr<Collector> collector_;
  std::string collect_nonce_;
  std::optional<StoredModel> candidate_;
  std::string last_collection_;

  std::mutex publish_mutex_;
  std::atomic<int64_t> frames_in_{0}, poses_out_{0};
  std::atomic<bool> running_{false};
  std::atomic<bool> bus_lost_{false};
  std::atomic<bool> status_requested_{false};
  std::mutex status_mutex_;
  std::condition_variable status_wake_;
  std::vector<Answer> pending_answers_;  // answers found under state_mutex_, published by the status thread
  std::thread handle_thread_, status_thread_;
  // Work that waits on the disk (collection writes, save's export) runs on io_thread_,
  // in order, never on the LCM handling thread; a full queue drops and counts a sample.
  BoundedQueue<std::function<void()>> io_tasks_{512};
  std::atomic<bool> io_closing_{false};
  std::thread io_thread_;
  int64_t collection_generation_ = 0;  // under state_mutex_: which collection a queued sample is for
};

// Microseconds since the epoch (the send-time clock of commands).
int64_t WallClockUs();

}  // namespace nanotune::services
