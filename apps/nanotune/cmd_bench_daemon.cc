// `nanotune bench daemon`: a bounded load test of the daemon in-process (memq://):
// frames at --frame-hz and odometry at --odometry-hz for --seconds while a fine-tune
// runs, reporting frame-to-pose latency (median, p99, max) and drops as one JSON
// object. The frames are a simulated flight rendered at the frame rate.
//
// --soak adds what a hostile bus carries, at --hostile-hz, to a daemon that takes
// signed commands: forged commands (another key), replays of the genuine status
// commands sent once a second, oversized frames, far-future frames and NaN
// odometry, in turn; and reports resident memory at the start and the end, what was
// sent of each kind and the daemon's rejects by cause (`hostile_rejected` holds, per
// kind, whether its cause counted at least as many as were sent).
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/data_dir.h"
#include "core/data/flight_log.h"
#include "core/data/lcm_messages.h"
#include "core/sim/simulator.h"
#include "services/daemon.h"

namespace nanotune::apps {
namespace {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

struct PoseTimes {
  std::mutex mutex;
  std::map<int64_t, Clock::time_point> sent;  // frame seq -> publish time
  std::vector<double> latency_ms;             // publish -> pose received
  std::vector<double> daemon_latency_ms;      // the daemon's own figure
  std::string finetune_state;
  std::string finetune_nonce;
  void OnPose(const lcm::ReceiveBuffer* b, const std::string&) {
    const auto now = Clock::now();
    services::RejectCause cause;
    auto pose = services::DecodeChecked<nanotune_msgs::pose_estimate_t>(b->data, static_cast<int>(b->data_size), &cause);
    if (!pose) return;
    std::lock_guard lock(mutex);
    auto it = sent.find(pose->frame_seq);
    if (it == sent.end()) return;
    latency_ms.push_back(std::chrono::duration<double, std::milli>(now - it->second).count());
    daemon_latency_ms.push_back(pose->latency_us / 1000.0);
  }
  void OnStatus(const lcm::ReceiveBuffer* b, const std::string&) {
    services::RejectCause cause;
    auto status = services::DecodeChecked<nanotune_msgs::daemon_status_t>(b->data, static_cast<int>(b->data_size), &cause);
    if (!status) return;
    std::lock_guard lock(mutex);
    if (status->answer_nonce == finetune_nonce && !finetune_nonce.empty()) finetune_state = status->answer_state;
  }
};

// The process's resident set (VmRSS), MB.
double ResidentMb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  }
  return -1.0;
}

// The hostile kinds of --soak, the reject cause each must be counted under, in turn.
struct HostileKind {
  const char* name;
  const char* cause;
};
constexpr HostileKind kHostileKinds[] = {{"forged", "bad_tag"},
                                         {"replayed", "replayed_command"},
                                         {"oversized", "oversized"},
                                         {"far_future", "time_jump"},
                                         {"nan", "not_finite"}};

double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  return values[k];
}

CommandRunner SetupBenchDaemon(CLI::App& app) {
  struct Options {
    double seconds = 20.0;
    double frame_hz = 48.0;
    double odometry_hz = 100.0;
    bool no_finetune = false;
    std::string method = "all";
    int threads = 0;
    std::string model = ShippedModelPath().string();
    bool soak = false;
    double hostile_hz = 10.0;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--seconds", opt->seconds, "Load duration")->capture_default_str()->check(PositiveAtMost(3600));
  app.add_option("--frame-hz", opt->frame_hz, "Camera frame rate")->capture_default_str()->check(RealIn(1.0, 100.0));
  app.add_option("--odometry-hz", opt->odometry_hz, "Odometry rate")->capture_default_str()->check(PositiveAtMost(1000));
  app.add_flag("--no-finetune", opt->no_finetune, "Measure without a fine-tune running");
  app.add_option("--method", opt->method, "Fine-tuning method of the background job")->capture_default_str();
  AddThreadsOption(app, opt->threads, /*allow_default=*/true)
      ->description("Fine-tuning threads; 0: the daemon's default (the cores inference does not use)");
  app.add_option("--model", opt->model, "ONNX model")->capture_default_str()->check(CLI::ExistingFile);
  app.add_flag("--soak", opt->soak,
               "Signed commands, and a hostile mix (forged, replayed, oversized, far-future, NaN) at --hostile-hz; "
               "reports RSS at start and end and whether every hostile kind was rejected");
  app.add_option("--hostile-hz", opt->hostile_hz, "Hostile messages per second with --soak")
      ->capture_default_str()->check(PositiveAtMost(1000));
  return [opt]() {
    char dir_template[] = "/tmp/nanotune-bench-daemon-XXXXXX";
    if (mkdtemp(dir_template) == nullptr) throw std::runtime_error("cannot create a temporary state dir");
    const std::string dir = dir_template;
    struct Cleanup {
      std::string dir;
      ~Cleanup() {
        std::error_code ignored;
        fs::remove_all(dir, ignored);
      }
    } cleanup{dir};

    // At most 30 s are rendered and played in a loop (a 10-minute soak would otherwise
    // hold half a gigabyte of frames).
    sim::FlightSpec spec;
    spec.duration_s = std::min(opt->seconds, 30.0);
    spec.rate_hz = opt->frame_hz;
    spec.seed = 7;
    std::cerr << "bench daemon: rendering " << static_cast<int>(spec.duration_s * opt->frame_hz) << " frames\n";
    const data::Flight flight = sim::SimulateFlight(spec);
    // The background fine-tune's collection: the same flight at 4 Hz.
    data::Flight training;
    training.name = "bench";
    for (size_t k = 0; k < flight.samples.size(); k += std::max<size_t>(1, static_cast<size_t>(opt->frame_hz / 4))) {
      training.samples.push_back(flight.samples[k]);
    }
    fs::create_directories(dir + "/state/collections");
    const std::string collection = dir + "/state/collections/bench.lcmlog";
    data::WriteFlightLog(training, collection);

    services::DaemonOptions options;
    options.model_path = opt->model;
    options.state_dir = dir + "/state";
    options.insecure_commands = !opt->soak;
    options.threads = opt->threads;
    // --soak: commands signed under a key of its own.
    const std::string key = services::RandomNonce() + services::RandomNonce();
    if (opt->soak) {
      options.key_file = dir + "/key";
      std::ofstream(options.key_file) << key << "\n";
      chmod(options.key_file.c_str(), 0600);
    }
    auto make_command = [&](const std::string& name, const std::string& args) {
      nanotune_msgs::daemon_command_t command{};
      command.utime = services::WallClockUs();
      command.nonce = services::RandomNonce();
      command.command = name;
      command.args_json = args;
      if (opt->soak) services::SignCommand(command, key);
      return command;
    };
    lcm::LCM lcm("memq://");
    PoseTimes times;
    lcm.subscribe(options.channels.pose, &PoseTimes::OnPose, &times);
    lcm.subscribe(options.channels.status, &PoseTimes::OnStatus, &times);
    services::Daemon daemon(options, &lcm);
    daemon.Start();

    if (!opt->no_finetune) {
      // Enough epochs to outlast the load on any machine; the result is never swapped in,
      // and Stop() abandons the job at the end of its epoch. (A fixed 1000 epochs of `bn`
      // on these 90 frames took about 64 s on one EPYC core: a quiet 60 s soak saw it end.)
      const int epochs = std::max(1000, static_cast<int>(opt->seconds * 1000));  // --seconds is at most 3600
      nanotune_msgs::daemon_command_t command = make_command(
          "finetune", nlohmann::json({{"method", opt->method}, {"labels", "ideal"}, {"epochs", epochs},
                                      {"collection", fs::path(collection).filename().string()}})
                          .dump());
      {
        std::lock_guard lock(times.mutex);
        times.finetune_nonce = command.nonce;
      }
      lcm.publish(options.channels.command, &command);
      const auto wait_until = Clock::now() + std::chrono::seconds(10);
      while (Clock::now() < wait_until) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        std::lock_guard lock(times.mutex);
        if (!times.finetune_state.empty()) break;
      }
      std::lock_guard lock(times.mutex);
      if (times.finetune_state != "accepted") throw std::runtime_error("bench daemon: the fine-tune did not start (" + times.finetune_state + ")");
      std::cerr << "bench daemon: fine-tune running; loading for " << opt->seconds << " s\n";
    }

    // Resident memory once the daemon and its fine-tune run: what the load adds comes after.
    const double rss_start_mb = ResidentMb();
    // And after a warm-up (the fine-tune's first epoch allocates): growth is measured from here.
    const double warm_t = std::min(10.0, opt->seconds / 6);
    double rss_warm_mb = -1.0;
    // One schedule of frame, odometry and (--soak) hostile events, each published at its time.
    const auto start = Clock::now() + std::chrono::milliseconds(200);
    const double frame_dt = 1.0 / opt->frame_hz, odometry_dt = 1.0 / opt->odometry_hz;
    const double hostile_dt = opt->soak ? 1.0 / opt->hostile_hz : 1e300;
    size_t next_frame = 0;
    int64_t odometry_index = 0, hostile_index = 0, genuine_index = 0;
    const int64_t utime0 = flight.samples.front().utime;
    std::map<std::string, int64_t> hostile_sent;
    std::optional<nanotune_msgs::daemon_command_t> last_genuine;
    const size_t frames_to_send = static_cast<size_t>(opt->seconds * opt->frame_hz);
    const size_t rendered = flight.samples.size();
    while (next_frame < frames_to_send) {
      const double frame_t = next_frame * frame_dt, odometry_t = odometry_index * odometry_dt;
      const double hostile_t = (hostile_index + 0.5) * hostile_dt, genuine_t = opt->soak ? genuine_index + 0.25 : 1e300;
      const double next_t = std::min({frame_t, odometry_t, hostile_t, genuine_t});
      std::this_thread::sleep_until(start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(next_t)));
      const int64_t frame_utime = utime0 + static_cast<int64_t>(frame_t * 1e6);
      if (rss_warm_mb < 0 && next_t >= warm_t) rss_warm_mb = ResidentMb();
      if (next_t == frame_t) {
        const data::Sample& s = flight.samples[next_frame % rendered];
        nanotune_msgs::image_t frame = data::FrameMessage(s.image, frame_utime, static_cast<int64_t>(next_frame));
        {
          std::lock_guard lock(times.mutex);
          times.sent[static_cast<int64_t>(next_frame)] = Clock::now();
        }
        lcm.publish(options.channels.camera, &frame);
        ++next_frame;
      } else if (next_t == odometry_t) {
        const size_t k = static_cast<size_t>(odometry_t / frame_dt) % rendered;
        // A microsecond after the schedule time: never equal to a frame's utime.
        nanotune_msgs::odometry_t odometry = data::OdometryMessage(
            utime0 + static_cast<int64_t>(odometry_t * 1e6) + 1, flight.samples[k].odometry);
        lcm.publish(options.channels.odometry, &odometry);
        ++odometry_index;
      } else if (next_t == genuine_t) {
        last_genuine = make_command("status", "{}");
        lcm.publish(options.channels.command, &*last_genuine);
        ++genuine_index;
      } else {
        const HostileKind& kind = kHostileKinds[hostile_index % std::size(kHostileKinds)];
        const std::string name = kind.name;
        const data::Sample& s = flight.samples[next_frame % rendered];
        if (name == "forged") {
          nanotune_msgs::daemon_command_t forged = make_command("swap", "{}");
          services::SignCommand(forged, "not the daemon's key, but long enough");
          lcm.publish(options.channels.command, &forged);
        } else if (name == "replayed") {
          if (!last_genuine) {  // nothing to replay yet: the next kind's turn
            ++hostile_index;
            continue;
          }
          lcm.publish(options.channels.command, &*last_genuine);
        } else if (name == "oversized") {
          std::vector<uint8_t> bytes = data::EncodeMessage(data::FrameMessage(s.image, frame_utime, -1));
          bytes.resize(bytes.size() + 4096, 0);
          lcm.publish(options.channels.camera, bytes.data(), static_cast<unsigned>(bytes.size()));
        } else if (name == "far_future") {
          nanotune_msgs::image_t frame = data::FrameMessage(s.image, frame_utime + 3'600'000'000, -1);
          lcm.publish(options.channels.camera, &frame);
        } else {
          nanotune_msgs::odometry_t odometry = data::OdometryMessage(frame_utime + 2, s.odometry);
          odometry.x = std::numeric_limits<double>::quiet_NaN();
          lcm.publish(options.channels.odometry, &odometry);
        }
        ++hostile_sent[name];
        ++hostile_index;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the last poses
    bool finetune_running;
    {
      std::lock_guard lock(times.mutex);
      finetune_running = !opt->no_finetune && times.finetune_state == "accepted";
    }
    nlohmann::json drops = nlohmann::json::object();
    for (const auto& [cause, count] : daemon.rejects().NonZero()) drops[cause] = count;
    const double rss_end_mb = ResidentMb();
    daemon.Stop();
    std::lock_guard lock(times.mutex);
    const int64_t sent = static_cast<int64_t>(frames_to_send);
    const int64_t received = static_cast<int64_t>(times.latency_ms.size());
    nlohmann::json out = {{"benchmark", "daemon"},
                          {"seconds", opt->seconds},
                          {"frame_hz", opt->frame_hz},
                          {"odometry_hz", opt->odometry_hz},
                          {"finetune", opt->no_finetune ? "none" : opt->method},
                          {"finetune_threads", daemon.FineTuneThreads()},
                          {"finetune_running_throughout", opt->no_finetune ? false : finetune_running},
                          {"frames_sent", sent},
                          {"poses_received", received},
                          {"dropped_frames", sent - received},
                          {"rejects_by_cause", drops},
                          {"latency_median_ms", Percentile(times.latency_ms, 0.5)},
                          {"latency_p99_ms", Percentile(times.latency_ms, 0.99)},
                          {"latency_max_ms", Percentile(times.latency_ms, 1.0)},
                          {"daemon_latency_median_ms", Percentile(times.daemon_latency_ms, 0.5)},
                          {"daemon_latency_p99_ms", Percentile(times.daemon_latency_ms, 0.99)},
                          {"rss_start_mb", rss_start_mb},
                          {"rss_warm_mb", rss_warm_mb},
                          {"rss_end_mb", rss_end_mb},
                          {"rss_growth_after_warmup", rss_warm_mb > 0 ? rss_end_mb / rss_warm_mb - 1 : 0.0}};
    if (opt->soak) {
      nlohmann::json rejected = nlohmann::json::object();
      for (const HostileKind& kind : kHostileKinds) {
        const int64_t sent_of_kind = hostile_sent.count(kind.name) ? hostile_sent[kind.name] : 0;
        rejected[kind.name] = sent_of_kind > 0 && drops.value(kind.cause, int64_t{0}) >= sent_of_kind;
      }
      out["hostile_sent"] = hostile_sent;
      out["hostile_rejected"] = rejected;
    }
    std::cout << out.dump(2) << std::endl;
    return 0;
  };
}

NANOTUNE_REGISTER_BENCH("daemon", "Daemon load test: frame-to-pose latency and drops under a fine-tune (JSON)",
                        SetupBenchDaemon);

}  // namespace
}  // namespace nanotune::apps
