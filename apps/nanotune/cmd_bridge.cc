// `nanotune bridge aideck --host H --port P --lcm URL`: the AI-deck's WiFi camera
// stream (CPX) as image_t frames on LCM (docs/daemon.md). `bridge crazyflie`: the
// drone's state estimate through cflib as odometry_t on the host's clock, and
// `bridge crazyflie-sim`: a fake Crazyflie playing a flight's odometry (docs/hardware.md).
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <iostream>
#include <thread>

#include <lcm/lcm-cpp.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/python_parts.h"
#include "core/data/flight_log.h"
#include "core/data/lcm_messages.h"
#include "services/aideck_bridge.h"
#include "services/crazyflie_odometry.h"
#include "services/daemon.h"
#include "services/message_intake.h"

namespace nanotune::apps {
namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

CommandRunner SetupAiDeck(CLI::App& app) {
  struct Options {
    std::string host = "192.168.4.1";
    int port = 5000;
    std::string url;
    std::string channel = "NANOTUNE_CAMERA";
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "Read the AI-deck's WiFi image stream (Bitcraze CPX, raw or JPEG), turn each HM01B0 image into the 160x96 "
      "frame Frontnet takes (binned to 162 columns, centre 160x96), publish image_t. Reconnects when the stream "
      "ends; stops on SIGINT/SIGTERM.");
  app.add_option("--host", opt->host, "AI-deck address")->capture_default_str();
  app.add_option("--port", opt->port, "Streamer TCP port")->capture_default_str()->check(IntegerIn(1, 65535));
  app.add_option("--lcm", opt->url, "LCM URL to publish on")->required();
  return [opt]() {
    lcm::LCM lcm(opt->url);
    if (!lcm.good()) throw std::runtime_error("bridge: cannot open LCM at " + opt->url);
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    int64_t seq = 0;
    services::AiDeckBridge bridge(opt->host, opt->port, [&](const cv::Mat& frame) {
      nanotune_msgs::image_t message = data::FrameMessage(frame, services::WallClockUs(), seq++);
      lcm.publish(opt->channel, &message);
    });
    while (!g_stop) {
      try {
        const std::string ended = bridge.RunOnce(g_stop);
        std::cerr << "bridge: " << ended << " after " << bridge.frames() << " frames\n";
      } catch (const std::exception& e) {
        std::cerr << e.what() << "; retrying in 1 s\n";
      }
      for (int k = 0; k < 10 && !g_stop; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    for (const auto& [cause, count] : bridge.discarded()) std::cerr << "bridge: discarded " << count << " (" << cause << ")\n";
    return 0;
  };
}

// What the link's lines say besides samples, counted for the summary.
struct LinkCounters {
  int64_t connections = 0, link_losses = 0, failed_attempts = 0, garbled_lines = 0;
};

std::string CountersLine(const services::CrazyflieOdometry& odometry, const LinkCounters& link) {
  std::string line = "connections " + std::to_string(link.connections) + ", link losses " +
                     std::to_string(link.link_losses) + ", failed attempts " + std::to_string(link.failed_attempts);
  for (const auto& [name, count] : odometry.counters()) line += ", " + name + " " + std::to_string(count);
  return line + ", garbled " + std::to_string(link.garbled_lines);
}

// Handles one line of nanotune_crazyflie.link; false on a fatal one (X).
bool HandleLinkLine(const std::string& line, services::CrazyflieOdometry& odometry, LinkCounters& link,
                    const std::function<void(const nanotune_msgs::odometry_t&)>& publish) {
  if (line.empty()) return true;
  const std::string rest = line.size() > 2 ? line.substr(2) : "";
  switch (line[0]) {
    case 'S':
      if (const std::optional<services::CrazyflieSample> sample = services::ParseSampleLine(line)) {
        if (const auto message = odometry.Convert(*sample)) publish(*message);
      } else {
        ++link.garbled_lines;
      }
      return true;
    case 'C':
      ++link.connections;
      std::cerr << "bridge crazyflie: logging from " << rest << " (connection " << link.connections << ")\n";
      return true;
    case 'L':
      ++link.link_losses;
      std::cerr << "bridge crazyflie: link lost (" << rest << "); reconnecting\n";
      return true;
    case 'F':
      ++link.failed_attempts;
      std::cerr << "bridge crazyflie: connection attempt failed (" << rest << "); retrying\n";
      return true;
    case 'X':
      std::cerr << "bridge crazyflie: " << rest << "\n";
      return false;
    default:
      ++link.garbled_lines;
      return true;
  }
}

// The exit code of a child after waitpid, or 128 + signal.
int ExitCodeOf(pid_t pid) {
  int status = 0;
  if (waitpid(pid, &status, 0) < 0) return 1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

CommandRunner SetupCrazyflie(CLI::App& app) {
  struct Options {
    std::string uri, url, stats;
    std::string channel = "NANOTUNE_ODOMETRY";
    std::string variables =
        "stateEstimate.x,stateEstimate.y,stateEstimate.z,stateEstimate.yaw,stateEstimate.vx,stateEstimate.vy,"
        "stateEstimate.vz";
    int period_ms = 10;
    services::CrazyflieOdometry::Options odometry;
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "Log the Crazyflie's state estimate through Bitcraze's cflib (run with $NANOTUNE_PYTHON, default python3) "
      "and publish it as odometry_t: the drone's ms tick mapped onto host utime, yaw in rad. Reconnects with "
      "back-off; refuses repeated, stale, non-finite and out-of-range samples and counts them. Stops on "
      "SIGINT/SIGTERM.");
  app.add_option("--uri", opt->uri, "cflib URI: radio://0/80/2M/E7E7E7E7E7, usb://0, udp://127.0.0.1:19850, ...")
      ->required();
  app.add_option("--lcm", opt->url, "LCM URL to publish on")->required();
  app.add_option("--channel", opt->channel, "LCM channel")->capture_default_str();
  app.add_option("--variables", opt->variables,
                 "The seven log variables x, y, z (m), yaw (deg), vx, vy, vz (m/s), comma-separated (another "
                 "estimator's names)")
      ->capture_default_str();
  app.add_option("--period-ms", opt->period_ms, "Log period (10 = 100 Hz)")->capture_default_str()->check(IntegerIn(10, 2540));
  app.add_option("--max-position", opt->odometry.max_abs_position_m, "|x|, |y|, |z| above this (m) are refused")
      ->capture_default_str()->check(PositiveAtMost(1e6));
  app.add_option("--max-speed", opt->odometry.max_abs_speed_mps, "|vx|, |vy|, |vz| above this (m/s) are refused")
      ->capture_default_str()->check(PositiveAtMost(1e6));
  app.add_option("--stats", opt->stats, "Write the counters here as JSON when stopping");
  return [opt]() {
    if (opt->period_ms % 10 != 0) throw std::invalid_argument("--period-ms " + std::to_string(opt->period_ms) + ": not a multiple of 10");
    lcm::LCM lcm(opt->url);
    if (!lcm.good()) throw std::runtime_error("bridge crazyflie: cannot open LCM at " + opt->url);
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    opt->odometry.period_ms = opt->period_ms;
    services::CrazyflieOdometry odometry(opt->odometry);
    LinkCounters link;
    const auto publish = [&](const nanotune_msgs::odometry_t& message) { lcm.publish(opt->channel, &message); };
    const PythonChild child = SpawnPythonModule(
        "nanotune_crazyflie.link",
        {"--uri", opt->uri, "--variables", opt->variables, "--period-ms", std::to_string(opt->period_ms)});
    std::string buffer;
    bool fatal = false;
    auto last_report = std::chrono::steady_clock::now();
    int64_t reported_published = 0;
    while (!fatal) {
      if (g_stop) kill(child.pid, SIGTERM);
      pollfd pfd{child.stdout_fd, POLLIN, 0};
      if (poll(&pfd, 1, 200) < 0 && errno != EINTR) break;
      if (pfd.revents == 0) continue;
      char chunk[4096];
      const ssize_t n = read(child.stdout_fd, chunk, sizeof chunk);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;  // the link exited
      buffer.append(chunk, static_cast<size_t>(n));
      for (size_t end; (end = buffer.find('\n')) != std::string::npos;) {
        fatal = fatal || !HandleLinkLine(buffer.substr(0, end), odometry, link, publish);
        buffer.erase(0, end + 1);
      }
      const auto now = std::chrono::steady_clock::now();
      if (now - last_report > std::chrono::seconds(10) && odometry.counters().at("published") != reported_published) {
        std::cerr << "bridge crazyflie: " << CountersLine(odometry, link) << "\n";
        reported_published = odometry.counters().at("published");
        last_report = now;
      }
    }
    close(child.stdout_fd);
    if (fatal) {
      // The link exits by itself after a fatal line; cflib's threads may hold it up.
      bool reaped = false;
      for (int k = 0; k < 20 && !reaped; ++k) {
        reaped = waitpid(child.pid, nullptr, WNOHANG) == child.pid;
        if (!reaped) std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      if (!reaped) {
        kill(child.pid, SIGTERM);
        ExitCodeOf(child.pid);
      }
      return 2;
    }
    const int link_code = ExitCodeOf(child.pid);
    // Without cflib (3) or an interpreter (127) the child's one line says it all.
    if (link_code == 3 || link_code == 127) return link_code;
    std::cerr << "bridge crazyflie: " << CountersLine(odometry, link) << "\n";
    if (!opt->stats.empty()) {
      nlohmann::json stats = odometry.counters();
      stats["connections"] = link.connections;
      stats["link_losses"] = link.link_losses;
      stats["failed_attempts"] = link.failed_attempts;
      stats["garbled_lines"] = link.garbled_lines;
      std::ofstream(opt->stats) << stats.dump(2) << "\n";
    }
    if (g_stop) return 0;
    return link_code != 0 ? link_code : 1;
  };
}

CommandRunner SetupCrazyflieSim(CLI::App& app) {
  struct Options {
    std::string flight, host = "127.0.0.1";
    int port = 19850;
    double jitter_ms = 0.0, loss = 0.0, drift_ppm = 0.0, uptime_s = 2.0, reboot_downtime = 1.0, link_loss_for = 1.0,
           linger_s = 0.5;
    std::optional<double> reboot_at, link_loss_at;
    uint64_t seed = 1;
    int protocol_version = 6;
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "A fake Crazyflie for cflib on udp://HOST:PORT (the firmware's software-in-the-loop transport): it plays the "
      "flight's odometry in real time as stateEstimate.x/y/z (m), .yaw (deg), .vx/vy/vz, each sample held until "
      "the next, from the first log block started until the flight ends. Prints JSON lines (playing: start and "
      "boot utimes; rebooted; finished).");
  app.add_option("--flight", opt->flight, "Flight log (.lcmlog) with NANOTUNE_ODOMETRY")->required()->check(CLI::ExistingFile);
  app.add_option("--port", opt->port, "UDP port")->capture_default_str()->check(IntegerIn(1, 65535));
  app.add_option("--host", opt->host, "Address to listen on")->capture_default_str();
  app.add_option("--jitter-ms", opt->jitter_ms, "Log packets wait uniform [0, J] ms (in order)")->check(RealIn(0, 1000));
  app.add_option("--loss", opt->loss, "Probability that a log packet is lost")->check(RealIn(0, 1, false, true));
  app.add_option("--drift-ppm", opt->drift_ppm, "The drone's clock runs fast by this")->check(RealIn(-1000, 1000));
  app.add_option("--uptime", opt->uptime_s, "Seconds since boot when the fake starts")->check(RealIn(0, 16000));
  app.add_option("--reboot-at", opt->reboot_at, "Reboot this many s into the flight")->check(RealIn(0, 1e6));
  app.add_option("--reboot-downtime", opt->reboot_downtime, "Seconds silent while rebooting")->check(RealIn(0, 60));
  app.add_option("--link-loss-at", opt->link_loss_at, "Lose the link this many s into the flight")->check(RealIn(0, 1e6));
  app.add_option("--link-loss-for", opt->link_loss_for, "Seconds without a link")->check(RealIn(0, 600));
  app.add_option("--linger", opt->linger_s, "Seconds of the last sample after the flight ends")->check(RealIn(0, 1e6));
  AddSeedOption(app, opt->seed, "Seed of the jitter and the loss");
  app.add_option("--protocol-version", opt->protocol_version,
                 "CRTP protocol version it answers (below 4, cflib uses the V1 TOC and log-block commands)")
      ->capture_default_str()->check(IntegerIn(1, 255));
  return [opt]() -> int {
    std::vector<std::string> args = {"--flight", opt->flight, "--port", std::to_string(opt->port), "--host", opt->host,
                                     "--jitter-ms", PlainNumber(opt->jitter_ms), "--loss", PlainNumber(opt->loss),
                                     "--drift-ppm", PlainNumber(opt->drift_ppm), "--uptime-s", PlainNumber(opt->uptime_s),
                                     "--reboot-downtime", PlainNumber(opt->reboot_downtime), "--link-loss-for",
                                     PlainNumber(opt->link_loss_for), "--linger-s", PlainNumber(opt->linger_s),
                                     "--seed", std::to_string(opt->seed), "--protocol-version",
                                     std::to_string(opt->protocol_version)};
    if (opt->reboot_at) args.insert(args.end(), {"--reboot-at", PlainNumber(*opt->reboot_at)});
    if (opt->link_loss_at) args.insert(args.end(), {"--link-loss-at", PlainNumber(*opt->link_loss_at)});
    ExecPythonModule("nanotune_crazyflie.fake", args);
  };
}

CommandRunner SetupFramesSim(CLI::App& app) {
  struct Options {
    std::string flight, url;
    int64_t start_utime = 0;
    double latency_ms = 15.0;
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "Publish a flight log's camera frames (and its motion capture, as a mocap system on the host would) in real "
      "time on the host's clock, as `bridge aideck` publishes a deck's: frame i goes out at --start-utime plus its "
      "offset in the flight plus --latency-ms, stamped with that time. With the start utime `bridge crazyflie-sim` "
      "prints, frames and odometry are on one clock, for running the ground station without a drone.");
  app.add_option("--flight", opt->flight, "Flight log (.lcmlog)")->required()->check(CLI::ExistingFile);
  app.add_option("--lcm", opt->url, "LCM URL to publish on")->required();
  app.add_option("--start-utime", opt->start_utime, "Host utime of the flight's first frame (default: now)")
      ->check(IntegerIn(0, int64_t{1} << 62));
  app.add_option("--latency-ms", opt->latency_ms,
                 "How long after its time a frame arrives (the WiFi link's delay; above the 10 ms log period, so that "
                 "the latest odometry before the frame is the flight's sample of that frame)")
      ->capture_default_str()->check(RealIn(0, 1000));
  return [opt]() {
    const data::FlightLogReadResult read = data::ReadFlightLog(opt->flight);
    if (read.flight.samples.empty()) throw std::invalid_argument(opt->flight + ": no frames with odometry to play");
    lcm::LCM lcm(opt->url);
    if (!lcm.good()) throw std::runtime_error("bridge frames-sim: cannot open LCM at " + opt->url);
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    const int64_t start = opt->start_utime > 0 ? opt->start_utime : services::WallClockUs();
    const int64_t first = read.flight.samples.front().utime;
    const int64_t latency_us = static_cast<int64_t>(std::llround(opt->latency_ms * 1000.0));
    const data::FlightChannels channels;
    int64_t seq = 0;
    for (const data::Sample& sample : read.flight.samples) {
      const int64_t due = start + (sample.utime - first) + latency_us;
      for (int64_t now = services::WallClockUs(); now < due && !g_stop; now = services::WallClockUs()) {
        std::this_thread::sleep_for(std::chrono::microseconds(std::min<int64_t>(due - now, 100'000)));
      }
      if (g_stop) break;
      // Stamped with its due time, not the publish time: a late wake-up here is the
      // player's, not the link's.
      const nanotune_msgs::image_t frame = data::FrameMessage(sample.image, due, seq++);
      lcm.publish(channels.camera, &frame);
      if (sample.drone_truth && sample.subject_truth) {
        const nanotune_msgs::mocap_pose_t drone = data::MocapMessage(due, "drone", *sample.drone_truth);
        const nanotune_msgs::mocap_pose_t subject = data::MocapMessage(due, "subject", *sample.subject_truth);
        lcm.publish(channels.drone_mocap, &drone);
        lcm.publish(channels.subject_mocap, &subject);
      }
    }
    std::cerr << "bridge frames-sim: published " << seq << " of " << read.flight.samples.size() << " frames\n";
    return 0;
  };
}

CommandRunner SetupBridge(CLI::App& bridge) {
  static const std::vector<CommandInfo> kinds = {
      {"aideck", "Bitcraze AI-deck WiFi camera stream (CPX) -> image_t", SetupAiDeck},
      {"crazyflie", "Crazyflie state estimate through cflib -> odometry_t", SetupCrazyflie},
      {"crazyflie-sim", "A fake Crazyflie on UDP playing a flight's odometry, for cflib and the tests",
       SetupCrazyflieSim},
      {"frames-sim", "A flight's camera frames and motion capture in real time on the host clock -> image_t",
       SetupFramesSim}};
  return AddSubcommands(bridge, kinds);
}

NANOTUNE_REGISTER_COMMAND("bridge", "Bridges from real cameras to the daemon's LCM channels", SetupBridge);

}  // namespace
}  // namespace nanotune::apps
