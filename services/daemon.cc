#include "services/daemon.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "core/nn/onnx_io.h"
#include "core/util/atomic_file.h"

namespace nanotune::services {
namespace {

namespace fs = std::filesystem;

template <typename T>
T Get(const nlohmann::json& value, const std::string& path, const std::string& key) {
  try {
    return value.get<T>();
  } catch (const nlohmann::json::exception&) {
    throw std::invalid_argument(path + ": \"" + key + "\" has the wrong type (" + value.dump() + ")");
  }
}

}  // namespace

int64_t WallClockUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

void ReadDaemonSettings(const std::string& path, DaemonOptions* o) {
  std::ifstream in(path);
  if (!in) return;
  nlohmann::json settings;
  try {
    settings = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(path + " is not valid JSON: " + e.what());
  }
  for (const auto& [key, value] : settings.items()) {
    if (key == "inference_threads") o->inference_threads = Get<int>(value, path, key);
    else if (key == "frame_queue") o->frame_queue = Get<int>(value, path, key);
    else if (key == "command_window_s") o->command_window_us = static_cast<int64_t>(Get<double>(value, path, key) * 1e6);
    else if (key == "status_period_s") o->status_period_s = Get<double>(value, path, key);
    else if (key == "health_dt_s") o->health.dt_s = Get<double>(value, path, key);
    else if (key == "health_window_pairs") o->health.window_pairs = Get<int>(value, path, key);
    else if (key == "health_min_pairs") o->health.min_pairs = Get<int>(value, path, key);
    else if (key == "health_threshold") o->health.threshold = Get<double>(value, path, key);
    else if (key == "auto_collect") o->auto_collect = Get<bool>(value, path, key);
    else if (key == "auto_collect_args") o->auto_collect_options = ParseCollectOptions(value.dump());
    else if (key == "max_nonces") o->max_nonces = static_cast<size_t>(std::max(0, Get<int>(value, path, key)));
    else if (key == "max_collect_duration_s") o->max_collect_duration_s = Get<double>(value, path, key);
    else if (key == "min_free_disk_mb") o->min_free_disk_mb = Get<double>(value, path, key);
    else if (key == "bus_reconnect_s") o->bus_reconnect_s = Get<double>(value, path, key);
    else {
      throw std::invalid_argument(path + ": unknown setting \"" + key +
                                  "\" (valid: inference_threads, frame_queue, command_window_s, status_period_s, "
                                  "health_dt_s, health_window_pairs, health_min_pairs, health_threshold, "
                                  "auto_collect, auto_collect_args, max_nonces, max_collect_duration_s, "
                                  "min_free_disk_mb, bus_reconnect_s)");
    }
  }
  if (o->inference_threads < 1 || o->frame_queue < 1 || !(o->status_period_s > 0) || !(o->health.dt_s > 0) ||
      o->health.window_pairs < 1 || o->health.min_pairs < 1 || o->command_window_us <= 0 || o->max_nonces < 1 ||
      !(o->max_collect_duration_s > 0) || !(o->min_free_disk_mb >= 0) || !(o->bus_reconnect_s >= 0)) {
    throw std::invalid_argument(path + ": counts, periods and windows must be positive");
  }
  // Bounds that keep the microsecond arithmetic on them far from overflow.
  if (o->health.dt_s > 3600 || o->command_window_us > 86'400'000'000 || o->max_collect_duration_s > 7 * 86400) {
    throw std::invalid_argument(path + ": health_dt_s is at most 3600, command_window_s 86400, "
                                "max_collect_duration_s 604800");
  }
}

Daemon::Daemon(DaemonOptions options, lcm::LCM* lcm)
    : options_(std::move(options)),
      lcm_(lcm),
      store_(options_.state_dir),
      health_(options_.health),
      assembler_([this](const data::Sample& s) { OnSample(s); },
                 [this](int64_t) { rejects_.Count(RejectCause::kNoOdometry, options_.channels.camera, "frame without odometry within 50 ms"); }) {
  if (lcm_ == nullptr || !lcm_->good()) throw std::runtime_error("daemon: the LCM instance is not usable");
  VerifierOptions verifier;
  verifier.window_us = options_.command_window_us;
  verifier.state_path = options_.state_dir + "/nonces.json";
  verifier.max_nonces = options_.max_nonces;
  if (!options_.key_file.empty()) {
    verifier.key = LoadCommandKey(options_.key_file);
  } else if (!options_.insecure_commands) {
    throw std::invalid_argument("daemon: pass --key-file FILE (owner-only) to accept signed commands, or "
                                "--insecure-commands to accept unsigned ones");
  }
  if (verifier.key && options_.insecure_commands) {
    throw std::invalid_argument("daemon: --key-file and --insecure-commands exclude each other");
  }
  verifier_ = std::make_unique<CommandVerifier>(verifier, WallClockUs());
  if (verifier_->insecure()) {
    std::cerr << "daemon: WARNING: --insecure-commands: ANY process on the LCM network can command this daemon "
                 "(collect, fine-tune, swap models). Use --key-file in the field.\n";
  }
  for (const std::string& path : RecoverPartialCollections(store_.collections_dir())) {
    store_.Record("collection_done", {{"file", fs::relative(path, options_.state_dir).string()}, {"recovered", true}});
  }
  std::optional<StoredModel> live = store_.LoadLastGood();
  for (const std::string& problem : store_.Problems()) std::cerr << "daemon: model store: " << problem << "\n";
  if (!live) {
    if (options_.model_path.empty()) throw std::invalid_argument("daemon: no good model in the state dir and no --model");
    auto model = std::make_shared<nn::Model>(nn::ImportOnnx(options_.model_path));
    if (!AllParametersFinite(*model)) throw std::invalid_argument("daemon: " + options_.model_path + " has non-finite parameters");
    const std::string id = store_.Add(*model, "base", "");
    store_.MakeLive(id);
    live = StoredModel{id, model};
  } else {
    std::cerr << "daemon: loaded the last good model " << live->id << " from " << options_.state_dir << "\n";
  }
  const std::vector<std::string> collections = store_.Collections();
  if (!collections.empty()) last_collection_ = collections.back();
  inference_ = std::make_unique<InferenceWorker>(
      *live, options_.inference_threads, static_cast<size_t>(options_.frame_queue),
      [this](const PoseResult& pose) { OnPose(pose); },
      [this](const FrameJob&) { rejects_.Count(RejectCause::kNonFinitePose, options_.channels.pose, "model output not finite"); });
  store_.Record("start", {{"model_id", live->id}, {"insecure_commands", verifier_->insecure()}});
}

Daemon::~Daemon() { Stop(); }

void Daemon::Start() {
  if (running_.exchange(true)) return;
  const DaemonChannels& c = options_.channels;
  lcm_->subscribe(c.camera, &Daemon::OnCamera, this);
  lcm_->subscribe(c.odometry, &Daemon::OnOdometry, this);
  lcm_->subscribe(c.drone_mocap, &Daemon::OnMocap, this);
  lcm_->subscribe(c.subject_mocap, &Daemon::OnMocap, this);
  lcm_->subscribe(c.command, &Daemon::OnCommand, this);
  handle_thread_ = std::thread([this] {
    // LCM 1.3.1's tcpq client closes its socket when the relay goes away, and a handle()
    // then aborts the process (FD_SET of -1); its next publish (the status, once a
    // second) connects again. So handling pauses while there is no socket, and goes on
    // when the relay is back; after bus_reconnect_s without one the bus is lost: the
    // caller stops the daemon cleanly (a collection's log completed) and exits.
    std::optional<std::chrono::steady_clock::time_point> lost_since;
    while (running_) {
      if (lcm_->getFileno() < 0) {
        const auto now = std::chrono::steady_clock::now();
        if (!lost_since) {
          lost_since = now;
          std::cerr << "daemon: the LCM connection is gone (a tcpq relay closed it); reconnecting for "
                    << options_.bus_reconnect_s << " s\n";
        }
        if (std::chrono::duration<double>(now - *lost_since).count() > options_.bus_reconnect_s) {
          std::cerr << "daemon: the LCM bus is lost\n";
          bus_lost_ = true;
          if (options_.on_bus_lost) options_.on_bus_lost();
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        continue;
      }
      if (lost_since) {
        std::cerr << "daemon: the LCM connection is back\n";
        lost_since.reset();
      }
      lcm_->handleTimeout(50);
    }
  });
  io_thread_ = std::thread([this] { RunIoThread(); });
  status_thread_ = std::thread([this] {
    bool alarm = false;
    while (running_) {
      {
        std::unique_lock lock(status_mutex_);
        status_wake_.wait_for(lock, std::chrono::duration<double>(options_.status_period_s),
                              [&] { return !running_ || status_requested_.load(); });
      }
      if (!running_) break;
      status_requested_ = false;
      std::vector<Answer> answers;
      {
        std::lock_guard lock(status_mutex_);
        answers.swap(pending_answers_);
      }
      for (const Answer& answer : answers) PublishStatus(answer);
      const HealthReading reading = health_.Reading();
      if (reading.alarm && !alarm) {
        std::cerr << "daemon: health alarm: residual " << reading.residual << " > " << options_.health.threshold
                  << " over " << reading.pairs << " pairs\n";
        store_.Record("alarm", {{"residual", reading.residual}, {"pairs", reading.pairs}});
        bool collecting;
        {
          std::lock_guard lock(state_mutex_);
          collecting = collector_ != nullptr;
        }
        if (options_.auto_collect && !collecting) {
          try {
            StartCollection(options_.auto_collect_options, "");
          } catch (const std::exception& e) {
            std::cerr << "daemon: no automatic collection: " << e.what() << "\n";
          }
        }
      }
      alarm = reading.alarm;
      PublishStatus(std::nullopt);
    }
  });
  PublishStatus(std::nullopt);
}

void Daemon::Stop() {
  if (!running_.exchange(false)) {
    if (inference_) inference_->Stop();
    return;
  }
  finetune_.Abandon();  // a fine-tune's result is not stored after this
  status_wake_.notify_all();
  if (status_thread_.joinable()) status_thread_.join();
  if (handle_thread_.joinable()) handle_thread_.join();
  io_closing_ = true;
  io_tasks_.Close();  // what is queued still runs
  if (io_thread_.joinable()) io_thread_.join();
  inference_->Stop();
  std::lock_guard lock(state_mutex_);
  if (collector_) {
    collector_->Finish();
    store_.Record("collection_done", {{"file", fs::relative(collector_->path(), options_.state_dir).string()},
                                      {"frames", collector_->frames()}, {"stopped", true}});
    collector_.reset();
  }
}

std::string Daemon::live_model_id() const { return inference_->model().id; }

void Daemon::RequestStatus() {
  status_requested_ = true;
  status_wake_.notify_all();
}

void Daemon::OnCamera(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
  const auto arrival = std::chrono::steady_clock::now();
  RejectCause cause;
  std::optional<nanotune_msgs::image_t> message =
      DecodeChecked<nanotune_msgs::image_t>(buffer->data, static_cast<int>(buffer->data_size), &cause);
  if (!message) return rejects_.Count(cause, channel, "");
  std::string detail;
  if (auto bad = ValidateFrame(*message, &detail)) return rejects_.Count(*bad, channel, detail);
  if (!InOrder(camera_time_, message->utime, channel)) return;
  cv::Mat image = data::FrameImage(*message);
  if (!inference_->Submit({message->utime, message->seq, image, arrival})) {
    rejects_.Count(RejectCause::kQueueFull, channel, "inference busy");
  } else {
    ++frames_in_;
  }
  assembler_.AddFrame(message->utime, std::move(image));
}

void Daemon::OnOdometry(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
  RejectCause cause;
  auto message = DecodeChecked<nanotune_msgs::odometry_t>(buffer->data, static_cast<int>(buffer->data_size), &cause);
  if (!message) return rejects_.Count(cause, channel, "");
  std::string detail;
  if (auto bad = ValidateOdometry(*message, &detail)) return rejects_.Count(*bad, channel, detail);
  if (!InOrder(odometry_time_, message->utime, channel)) return;
  assembler_.AddOdometry(message->utime, data::OdometryPose(*message));
}

void Daemon::OnMocap(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
  RejectCause cause;
  auto message = DecodeChecked<nanotune_msgs::mocap_pose_t>(buffer->data, static_cast<int>(buffer->data_size), &cause);
  if (!message) return rejects_.Count(cause, channel, "");
  std::string detail;
  if (auto bad = ValidateMocap(*message, &detail)) return rejects_.Count(*bad, channel, detail);
  const bool drone = channel == options_.channels.drone_mocap;
  if (!InOrder(drone ? drone_time_ : subject_time_, message->utime, channel)) return;
  if (drone) assembler_.AddDroneMocap(message->utime, data::MocapPose(*message));
  else assembler_.AddSubjectMocap(message->utime, data::MocapPose(*message));
}

bool Daemon::InOrder(TimeOrderGuard& guard, int64_t utime, const std::string& channel) {
  switch (guard.Check(utime)) {
    case TimeOrderGuard::Verdict::kAccepted:
      return true;
    case TimeOrderGuard::Verdict::kNewStream:
      std::cerr << "daemon: " << channel << " restarted at utime " << utime << " (a new stream; "
                << guard.new_streams() << " so far)\n";
      // Pairs across two streams mean nothing: the health window starts afresh.
      if (&guard == &camera_time_) health_.Reset();
      return true;
    case TimeOrderGuard::Verdict::kBackwards:
      rejects_.Count(RejectCause::kTimeBackwards, channel, "utime " + std::to_string(utime));
      return false;
    case TimeOrderGuard::Verdict::kJump:
      rejects_.Count(RejectCause::kTimeJump, channel, "utime " + std::to_string(utime));
      return false;
  }
  return false;
}

void Daemon::RunIoThread() {
  for (;;) {
    std::optional<std::function<void()>> task = io_tasks_.Pop(std::chrono::milliseconds(100));
    if (task) {
      (*task)();
    } else if (io_closing_ && io_tasks_.size() == 0) {
      return;
    }
  }
}

void Daemon::OnSample(const data::Sample& sample) {
  health_.AddSample(sample);
  int64_t generation;
  {
    std::lock_guard lock(state_mutex_);
    if (!collector_) return;
    generation = collection_generation_;
  }
  if (!io_tasks_.TryPush([this, sample, generation] { WriteSample(sample, generation); })) {
    rejects_.Count(RejectCause::kQueueFull, "collection", "the disk is behind: a sample was not collected");
  }
}

void Daemon::WriteSample(const data::Sample& sample, int64_t generation) {
  std::lock_guard lock(state_mutex_);
  if (!collector_ || generation != collection_generation_) return;
  bool ended = false;
  try {
    ended = collector_->Offer(sample);
  } catch (const std::exception& e) {
    std::cerr << "daemon: collection: sample at " << sample.utime << " not written: " << e.what() << "\n";
  }
  if (!ended) return;
  const std::string file = fs::relative(collector_->path(), options_.state_dir).string();
  store_.Record("collection_done", {{"file", file}, {"frames", collector_->frames()}});
  last_collection_ = collector_->path();
  if (!collect_nonce_.empty()) {
    const std::string stop_reason = collector_->stop_reason(), rate_note = collector_->rate_note();
    Answer answer{collect_nonce_, "collect", "done",
                  "collected " + std::to_string(collector_->frames()) + " frames into " + collector_->path() +
                      (stop_reason.empty() ? "" : " (" + stop_reason + ")") +
                      (rate_note.empty() ? "" : " (" + rate_note + ")")};
    answer.payload = {{"file", collector_->path()},
                      {"frames", collector_->frames()},
                      {"rate_hz", collector_->achieved_rate_hz()}};
    if (!stop_reason.empty()) answer.payload["stop_reason"] = stop_reason;
    if (!rate_note.empty()) answer.payload["rate_note"] = rate_note;
    std::lock_guard status_lock(status_mutex_);
    pending_answers_.push_back(std::move(answer));
  }
  collector_.reset();
  collect_nonce_.clear();
  RequestStatus();
}

int Daemon::FineTuneThreads() const {
  if (options_.threads > 0) return options_.threads;
  const int cores = static_cast<int>(std::thread::hardware_concurrency());
  return std::max(1, cores - options_.inference_threads);
}

void Daemon::OnPose(const PoseResult& pose) {
  nanotune_msgs::pose_estimate_t message{};
  message.utime = pose.utime;
  message.x = pose.pose.x;
  message.y = pose.pose.y;
  message.z = pose.pose.z;
  message.phi = pose.pose.phi;
  message.model_id = pose.model_id;
  message.frame_seq = pose.seq;
  message.latency_us = pose.latency_us;
  {
    std::lock_guard lock(publish_mutex_);
    lcm_->publish(options_.channels.pose, &message);
  }
  ++poses_out_;
  health_.AddPrediction(pose.utime, pose.pose);
}

void Daemon::OnCommand(const lcm::ReceiveBuffer* buffer, const std::string& channel) {
  RejectCause cause;
  auto command = DecodeChecked<nanotune_msgs::daemon_command_t>(buffer->data, static_cast<int>(buffer->data_size), &cause);
  if (!command) return rejects_.Count(cause, channel, "");
  // A command that does not verify is not answered: its nonce may be a genuine
  // client's (a copy with a zeroed tag, a replay), and that client waits for the
  // answer to its own command.
  try {
    if (auto bad = verifier_->Verify(*command, WallClockUs())) {
      return rejects_.Count(*bad, channel, "command \"" + command->command.substr(0, 32) + "\"");
    }
  } catch (const std::exception& e) {  // the nonce could not be recorded: the command must not run
    rejects_.Count(RejectCause::kBadCommand, channel, e.what());
    return Reply(*command, "rejected", e.what());
  }
  try {
    RunCommand(*command);
  } catch (const std::exception& e) {
    rejects_.Count(RejectCause::kBadCommand, channel, e.what());
    Reply(*command, "rejected", e.what());
  }
}

void Daemon::Reply(const nanotune_msgs::daemon_command_t& command, const std::string& state,
                   const std::string& message, nlohmann::json payload) {
  PublishStatus(Answer{command.nonce, command.command, state, message, std::move(payload)});
}

void Daemon::StartCollection(const CollectOptions& requested, const std::string& nonce) {
  CollectOptions options = requested;
  options.min_free_mb = options_.min_free_disk_mb;
  const double free_mb = FreeDiskMb(store_.collections_dir());
  if (free_mb < options_.min_free_disk_mb) {
    throw std::runtime_error("collect: " + std::to_string(static_cast<int64_t>(free_mb)) + " MB free in " +
                             store_.collections_dir() + ", below min_free_disk_mb " +
                             std::to_string(static_cast<int64_t>(options_.min_free_disk_mb)));
  }
  // The frame still waiting for its odometry arrived before the command: not part of it.
  assembler_.Flush();
  std::lock_guard lock(state_mutex_);
  const int index = static_cast<int>(store_.Collections().size());
  const std::string path = store_.collections_dir() + "/c" + std::to_string(index) + "-" +
                           std::to_string(WallClockUs()) + ".lcmlog";
  collector_ = std::make_unique<Collector>(path, options);
  ++collection_generation_;
  collect_nonce_ = nonce;
  store_.Record("collection_start", {{"file", fs::relative(path, options_.state_dir).string()},
                                     {"duration_s", options.duration_s}, {"rate_hz", options.rate_hz},
                                     {"size", options.size}, {"still_only", options.still_only},
                                     {"automatic", nonce.empty()}});
  RequestStatus();
}

void Daemon::MakeLive(const StoredModel& model) {
  store_.MakeLive(model.id);
  inference_->SetModel(model);
  health_.Reset();
}

void Daemon::RunCommand(const nanotune_msgs::daemon_command_t& command) {
  const std::string& name = command.command;
  if (name == "status") {
    return Reply(command, "done", "status", StatusJson());
  }
  if (name == "collect") {
    const CollectOptions options = ParseCollectOptions(command.args_json);
    if (options.duration_s > options_.max_collect_duration_s) {
      throw std::invalid_argument("collect: duration_s " + std::to_string(options.duration_s) +
                                  " is above this daemon's max_collect_duration_s " +
                                  std::to_string(options_.max_collect_duration_s) + " (DIR/daemon.json)");
    }
    {
      std::lock_guard lock(state_mutex_);
      if (collector_) {
        rejects_.Count(RejectCause::kBusy, options_.channels.command, "collect while collecting");
        return Reply(command, "rejected", "busy: a collection is running");
      }
    }
    StartCollection(options, command.nonce);
    return Reply(command, "accepted", "collecting");
  }
  if (name == "finetune") {
    std::string default_collection;
    {
      std::lock_guard lock(state_mutex_);
      default_collection = last_collection_;
    }
    // A collection is named, and read from DIR/collections/ only.
    nlohmann::json args = nlohmann::json::parse(command.args_json.empty() ? "{}" : command.args_json);
    if (args.is_object() && args.contains("collection")) {
      if (!args["collection"].is_string()) throw std::invalid_argument("finetune: \"collection\" must be a name");
      const std::string path = ConfinedPath("collections", "collection", args["collection"].get<std::string>());
      if (!fs::is_regular_file(fs::symlink_status(path))) {
        throw std::invalid_argument("finetune: no collection \"" + args["collection"].get<std::string>() + "\" in " +
                                    store_.collections_dir());
      }
      args["collection"] = path;
    }
    FineTuneRequest request = ParseFineTuneRequest(args.dump(), default_collection, FineTuneThreads());
    if (!fs::exists(request.collection)) throw std::invalid_argument("finetune: no collection " + request.collection);
    const StoredModel base = inference_->model();
    const std::string nonce = command.nonce;
    const bool swap = request.swap;
    const std::string collection = request.collection;
    store_.Record("finetune_start", {{"collection", request.collection}, {"base", base.id},
                                     {"method", request.auto_method ? std::string("auto")
                                                                    : std::string(nn::ToString(request.options.method))},
                                     {"labels", data::ToString(request.options.labels)},
                                     {"epochs", request.options.epochs}, {"dt", request.options.dt_s}});
    const bool started = finetune_.Start(std::move(request), base.model, [this, nonce, id = base.id, swap](const FineTuneOutcome& outcome) {
      OnFineTuneDone(outcome, nonce, id, swap);
    });
    if (!started) {
      rejects_.Count(RejectCause::kBusy, options_.channels.command, "finetune while fine-tuning");
      return Reply(command, "rejected", "busy: a fine-tune is running");
    }
    RequestStatus();
    return Reply(command, "accepted", "fine-tuning on " + collection);
  }
  if (name == "swap") {
    std::optional<StoredModel> candidate;
    {
      std::lock_guard lock(state_mutex_);
      candidate = std::move(candidate_);
      candidate_.reset();
    }
    if (!candidate) return Reply(command, "failed", "no fine-tuned model has passed its checks since the last swap");
    MakeLive(*candidate);
    return Reply(command, "done", "live model " + candidate->id, {{"model_id", candidate->id}});
  }
  if (name == "rollback") {
    std::optional<StoredModel> previous = store_.Rollback();
    if (!previous) return Reply(command, "failed", "no previous good model to roll back to");
    inference_->SetModel(*previous);
    health_.Reset();
    return Reply(command, "done", "live model " + previous->id, {{"model_id", previous->id}});
  }
  if (name == "save") {
    const nlohmann::json args = nlohmann::json::parse(command.args_json.empty() ? "{}" : command.args_json);
    const StoredModel live = inference_->model();
    if (args.is_object() && args.contains("path")) {
      throw std::invalid_argument("save: \"path\" is not accepted; give \"name\" (the file is written under " +
                                  store_.dir() + "/exports/)");
    }
    if (args.is_object() && args.contains("name")) {
      if (!args["name"].is_string()) throw std::invalid_argument("save: \"name\" must be a file name");
      const std::string path = ConfinedPath("exports", "name", args["name"].get<std::string>());
      if (fs::exists(fs::symlink_status(path))) throw std::invalid_argument("save: " + path + " exists already");
      // The export waits on the disk: it runs on the I/O thread, which answers.
      const bool queued = io_tasks_.TryPush([this, command, path, live] {
        try {
          fs::create_directories(store_.dir() + "/exports");
          WriteFileAtomically(path, OnnxBytes(*live.model, store_.dir() + "/models"), Overwrite::kNo);
          store_.Record("save", {{"model_id", live.id}, {"path", path}});
          Reply(command, "done", "saved " + live.id + " to " + path, {{"path", path}, {"model_id", live.id}});
        } catch (const std::exception& e) {
          Reply(command, "failed", std::string("save: ") + e.what());
        }
      });
      if (!queued) return Reply(command, "rejected", "busy: the disk is behind; try again");
      return Reply(command, "accepted", "exporting " + live.id + " to " + path);
    }
    return Reply(command, "done", "live model " + live.id + " is stored at " + store_.ModelPath(live.id),
                 {{"path", store_.ModelPath(live.id)}, {"model_id", live.id}});
  }
  rejects_.Count(RejectCause::kBadCommand, options_.channels.command, "unknown command " + name.substr(0, 32));
  Reply(command, "rejected", "unknown command \"" + name + "\" (valid: collect, finetune, swap, rollback, save, status)");
}

std::string Daemon::ConfinedPath(const std::string& folder, const std::string& argument,
                                 const std::string& name) const {
  // A plain name: no folder part, nothing hidden (the temporary files start with '.').
  const bool plain = !name.empty() && name.size() <= 200 && name.front() != '.' &&
                     name.find_first_of(std::string("/\\\0", 3)) == std::string::npos;
  if (!plain) {
    throw std::invalid_argument("\"" + argument + "\": \"" + name.substr(0, 200) + "\" is not a file name in " +
                                store_.dir() + "/" + folder + "/ (no '/', not starting with '.')");
  }
  return store_.dir() + "/" + folder + "/" + name;
}

void Daemon::OnFineTuneDone(const FineTuneOutcome& outcome, const std::string& nonce, const std::string& base_id,
                            bool swap) {
  Answer answer{nonce, "finetune", "failed", outcome.ok ? outcome.check.message : outcome.error};
  if (outcome.ok) {
    answer.payload = {{"check", train::ToJson(outcome.check)}, {"passed", outcome.check.passed},
                      {"seconds", outcome.seconds}, {"task_items", outcome.report.task_items},
                      {"sc_pairs", outcome.report.pairs}, {"notes", outcome.report.notes},
                      {"method", std::string(nn::ToString(outcome.method))}, {"blend", outcome.blend}};
    if (!outcome.trials.empty()) {  // method auto: what each method's candidate did
      nlohmann::json trials = nlohmann::json::array();
      for (const train::MethodTrial& trial : outcome.trials) {
        trials.push_back({{"method", std::string(nn::ToString(trial.method))}, {"blend", trial.blend},
                          {"passed", trial.check.passed},
                          {"message", trial.check.message}, {"check", train::ToJson(trial.check)}});
      }
      answer.payload["methods"] = std::move(trials);
    }
  }
  try {
    if (outcome.ok && outcome.check.passed) {
      const std::string id = store_.Add(*outcome.model, "ft", base_id);
      StoredModel stored{id, outcome.model};
      answer.state = "done";
      answer.payload["model_id"] = id;
      if (swap) {
        MakeLive(stored);
        answer.message += "; live";
      } else {
        std::lock_guard lock(state_mutex_);
        candidate_ = stored;
      }
    }
    store_.Record("finetune_done", {{"ok", outcome.ok}, {"message", answer.message}, {"payload", answer.payload}});
  } catch (const std::exception& e) {
    answer.state = "failed";
    answer.message = std::string("storing the fine-tuned model failed: ") + e.what();
  }
  PublishStatus(answer);
  RequestStatus();
}

std::string Daemon::StateName() const {
  bool collecting;
  {
    std::lock_guard lock(state_mutex_);
    collecting = collector_ != nullptr;
  }
  const bool tuning = finetune_.running();
  if (collecting && tuning) return "collecting+finetuning";
  if (collecting) return "collecting";
  if (tuning) return "finetuning";
  return "idle";
}

nlohmann::json Daemon::StatusJson() const {
  const HealthReading h = health_.Reading();
  nlohmann::json rejects = nlohmann::json::object();
  for (const auto& [cause, count] : rejects_.NonZero()) rejects[cause] = count;
  const std::string state = StateName();
  std::lock_guard lock(state_mutex_);
  return {{"state", state},
          {"model_id", inference_->model().id},
          {"candidate_model_id", candidate_ ? candidate_->id : ""},
          {"insecure_commands", verifier_->insecure()},
          {"frames_in", frames_in_.load()},
          {"poses_out", poses_out_.load()},
          {"rejects", rejects},
          {"health", {{"residual", h.residual}, {"pairs", h.pairs}, {"threshold", options_.health.threshold},
                      {"alarm", h.alarm}, {"subject_assumed_still", h.subject_assumed_still}}},
          {"collection", collector_ ? collector_->path() : ""},
          {"last_collection", last_collection_},
          {"store_problems", store_.Problems()}};
}

void Daemon::PublishStatus(const std::optional<Answer>& answer) {
  nanotune_msgs::daemon_status_t status{};
  status.utime = WallClockUs();
  status.state = StateName();
  status.insecure_commands = verifier_->insecure();
  status.model_id = inference_->model().id;
  {
    std::lock_guard lock(state_mutex_);
    status.candidate_model_id = candidate_ ? candidate_->id : "";
    if (collector_) {
      status.progress = collector_->progress();
      status.progress_text = "collecting " + std::to_string(collector_->frames()) + " frames into " + collector_->path();
    } else {
      status.progress = -1.0;
    }
  }
  if (finetune_.running() || status.progress < 0) {
    if (finetune_.running()) {
      status.progress = finetune_.progress();
      status.progress_text = finetune_.progress_text();
    }
  }
  status.frames_in = frames_in_.load();
  status.poses_out = poses_out_.load();
  for (const auto& [cause, count] : rejects_.NonZero()) {
    status.reject_causes.push_back(cause);
    status.reject_counts.push_back(count);
  }
  status.num_rejects = static_cast<int32_t>(status.reject_causes.size());
  const HealthReading h = health_.Reading();
  status.health_residual = h.residual;
  status.health_pairs = h.pairs;
  status.health_threshold = options_.health.threshold;
  status.alarm = h.alarm;
  nlohmann::json payload = {{"subject_assumed_still", h.subject_assumed_still}};
  if (answer) {
    status.answer_nonce = answer->nonce;
    status.answer_command = answer->command;
    status.answer_state = answer->state;
    status.answer_message = answer->message;
    payload = answer->payload;
  }
  status.payload_json = payload.dump();
  {
    std::lock_guard lock(publish_mutex_);
    lcm_->publish(options_.channels.status, &status);
  }
  if (answer) PublishAnswer(*answer, status.model_id);
}

void Daemon::PublishAnswer(const Answer& answer, const std::string& model_id) {
  nanotune_msgs::daemon_answer_t message{};
  message.utime = WallClockUs();
  message.nonce = answer.nonce;
  message.command = answer.command;
  message.state = answer.state;
  message.message = answer.message;
  message.model_id = model_id;
  message.payload_json = answer.payload.dump();
  if (verifier_->key()) SignAnswer(message, *verifier_->key());
  std::lock_guard lock(publish_mutex_);
  lcm_->publish(options_.channels.answer, &message);
}

}  // namespace nanotune::services
