// `nanotune bridge crazyflie` and `bridge crazyflie-sim` end to end, as processes over
// loopback: Bitcraze's cflib (pip, in a venv this test makes once under the build tree)
// connects to the fake Crazyflie over udp://, and the bridge publishes odometry_t on a
// tcpq:// bus (LCM's Java TCPService) that the test reads. The fake plays a simulated
// flight in real time, so each test takes the flight's 10 s (the collection's, 30 s).
#include <sys/file.h>
#include <sys/stat.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <iterator>
#include <map>
#include <mutex>
#include <numbers>
#include <optional>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "nanotune_msgs/odometry_t.hpp"
#include "test/common/cli_runner.h"
#include "test/services/daemon_test_util.h"
#include "test/services/process_util.h"

namespace nanotune::services {
namespace {

namespace fs = std::filesystem;
using testing::ChildProcess;
using testing::FreePort;
using testing::FreshDir;
using testing::ShippedModel;
using testing::WaitForPort;

constexpr double kFlightSeconds = 10.0;

// A Python with cflib: <build>/crazyflie_venv, made on first use (pip install cflib into
// a venv that also sees the system's packages) under a lock, since tests run in parallel.
std::string CflibPython() {
  static const std::string python = [] {
    const std::string venv = std::string(NANOTUNE_BINARY_DIR) + "/crazyflie_venv";
    const std::string command =
        "flock '" + venv + ".lock' sh -c \"'" + venv + "/bin/python' -c 'import cflib' 2>/dev/null || (rm -rf '" +
        venv + "' && python3 -m venv --system-site-packages '" + venv + "' && '" + venv +
        "/bin/python' -m pip install -q --disable-pip-version-check cflib)\" > '" + venv + ".log' 2>&1";
    return std::system(command.c_str()) == 0 ? venv + "/bin/python" : std::string();
  }();
  return python;
}

struct TestFlight {
  std::string path;
  std::vector<data::Sample> samples;
};

const TestFlight& Flight() {
  static const TestFlight flight = [] {
    TestFlight f;
    f.path = FreshDir("crazyflie_flight") + "/flight.lcmlog";
    const int rc = testing_cli::RunNanotune("simulate --domain field --duration " + std::to_string(kFlightSeconds) +
                                                " --rate 10 --seed 23 --out " + f.path,
                                            "/dev/null");
    if (rc == 0) f.samples = data::ReadFlightLog(f.path).flight.samples;
    return f;
  }();
  return flight;
}

// The published odometry, as the bus delivers it.
class OdometryListener {
 public:
  explicit OdometryListener(const std::string& url) : lcm_(url) {
    lcm_.subscribe("NANOTUNE_ODOMETRY", &OdometryListener::OnOdometry, this);
    thread_ = std::thread([this] {
      while (!stop_) lcm_.handleTimeout(50);
    });
  }
  ~OdometryListener() {
    stop_ = true;
    thread_.join();
  }
  std::vector<nanotune_msgs::odometry_t> messages() {
    std::lock_guard lock(mutex_);
    return messages_;
  }

 private:
  void OnOdometry(const lcm::ReceiveBuffer*, const std::string&, const nanotune_msgs::odometry_t* m) {
    std::lock_guard lock(mutex_);
    messages_.push_back(*m);
  }
  lcm::LCM lcm_;
  std::mutex mutex_;
  std::vector<nanotune_msgs::odometry_t> messages_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// The fake's JSON lines ("playing", "rebooted", "finished") from its log.
std::vector<nlohmann::json> FakeEvents(const std::string& log) {
  std::vector<nlohmann::json> events;
  std::ifstream in(log);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line[0] == '{') events.push_back(nlohmann::json::parse(line));
  }
  return events;
}

// True once the fake has bound its port (it says so on stderr), within `timeout_s`.
bool WaitForFake(const std::string& log, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    std::ifstream in(log);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (text.find(" plays ") != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

bool SameAsFlight(const nanotune_msgs::odometry_t& m, const data::Sample& s) {
  return m.x == static_cast<float>(s.odometry.x) && m.y == static_cast<float>(s.odometry.y) &&
         m.z == static_cast<float>(s.odometry.z) && std::abs(geometry::WrapAngle(m.yaw - s.odometry.phi)) <= 1e-5;
}

struct BridgeRun {
  std::vector<nanotune_msgs::odometry_t> messages;
  nlohmann::json stats;
  int64_t start_utime = 0;  // host utime when the flight's first sample started playing
  std::string dir;
};

// Plays the flight on the fake with `fake_flags`, the bridge on it, until the fake ends.
BridgeRun PlayThroughTheBridge(const std::string& name, const std::vector<std::string>& fake_flags) {
  BridgeRun run;
  run.dir = FreshDir("crazyflie_" + name);
  const int tcp_port = FreePort(), udp_port = FreePort();
  const std::string url = "tcpq://127.0.0.1:" + std::to_string(tcp_port);
  ChildProcess relay({"java", "-cp", "/usr/share/java/lcm.jar", "lcm.lcm.TCPService", std::to_string(tcp_port)},
                     run.dir + "/relay.log");
  EXPECT_TRUE(WaitForPort(tcp_port, 30)) << "LCM TCPService did not start; see " << run.dir << "/relay.log";
  OdometryListener listener(url);
  std::vector<std::string> fake_argv = {testing_cli::NanotuneBinary().string(), "bridge", "crazyflie-sim", "--flight",
                                        Flight().path, "--port", std::to_string(udp_port)};
  fake_argv.insert(fake_argv.end(), fake_flags.begin(), fake_flags.end());
  ChildProcess fake(fake_argv, run.dir + "/fake.log");
  EXPECT_TRUE(WaitForFake(run.dir + "/fake.log", 30)) << "see " << run.dir << "/fake.log";
  ChildProcess bridge({testing_cli::NanotuneBinary().string(), "bridge", "crazyflie", "--uri",
                       "udp://127.0.0.1:" + std::to_string(udp_port), "--lcm", url, "--stats", run.dir + "/stats.json"},
                      run.dir + "/bridge.log");
  EXPECT_EQ(fake.Wait(), 0) << "see " << run.dir << "/fake.log";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the last packets through the relay
  EXPECT_EQ(bridge.Kill(SIGTERM), 0) << "see " << run.dir << "/bridge.log";
  run.messages = listener.messages();
  std::ifstream stats(run.dir + "/stats.json");
  if (stats) run.stats = nlohmann::json::parse(stats);
  for (const auto& event : FakeEvents(run.dir + "/fake.log")) {
    if (event["event"] == "playing") run.start_utime = event["start_utime"];
  }
  return run;
}

class CrazyflieBridge : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << "build the nanotune target";
    python_ = CflibPython();
    ASSERT_FALSE(python_.empty()) << "could not make a venv with cflib; see " << NANOTUNE_BINARY_DIR
                                  << "/crazyflie_venv.log";
    setenv("NANOTUNE_PYTHON", python_.c_str(), 1);
    ASSERT_GE(Flight().samples.size(), 90u) << "nanotune simulate failed";
  }
  std::string python_;
};

// cflib connects to the fake announcing `protocol_version` (>= 4: the V2 commands), finds
// the four state-estimate variables as floats and logs 3 s of them.
void CheckCflibLogsTheFlight(const std::string& python, int protocol_version) {
  const std::string dir = FreshDir("crazyflie_cflib_v" + std::to_string(protocol_version));
  const int port = FreePort();
  ChildProcess fake({testing_cli::NanotuneBinary().string(), "bridge", "crazyflie-sim", "--flight", Flight().path,
                     "--port", std::to_string(port), "--linger", "0", "--protocol-version",
                     std::to_string(protocol_version)},
                    dir + "/fake.log");
  ASSERT_TRUE(WaitForFake(dir + "/fake.log", 30)) << "see " << dir << "/fake.log";
  // cflib's own synchronous API, as a user's script would use it.
  const std::string script = dir + "/log.py";
  std::ofstream(script) << R"(import json, sys, time
import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
cflib.crtp.init_drivers()
with SyncCrazyflie(sys.argv[1], cf=Crazyflie(rw_cache=None)) as scf:
    toc = scf.cf.log.toc.toc
    types = {n: toc["stateEstimate"][n].ctype for n in ("x", "y", "z", "yaw")}
    block = LogConfig("pose", 10)
    for n in ("x", "y", "z", "yaw"):
        block.add_variable("stateEstimate." + n)
    rows = []
    block.data_received_cb.add_callback(lambda tick, data, _: rows.append([data["stateEstimate." + n] for n in ("x", "y", "z", "yaw")]))
    scf.cf.log.add_config(block)
    block.start()
    time.sleep(3.0)
    block.stop()
print(json.dumps({"types": types, "rows": rows}))
)";
  const std::string out = dir + "/cflib.json";
  const std::string command = "'" + python + "' '" + script + "' udp://127.0.0.1:" + std::to_string(port) + " > '" +
                              out + "' 2> '" + dir + "/cflib.log'";
  ASSERT_EQ(std::system(command.c_str()), 0) << "see " << dir << "/cflib.log";
  fake.Kill(SIGTERM);
  std::ifstream in(out);
  const nlohmann::json result = nlohmann::json::parse(in);
  for (const char* name : {"x", "y", "z", "yaw"}) EXPECT_EQ(result["types"][name], "float") << name;
  const auto& rows = result["rows"];
  ASSERT_GE(rows.size(), 250u);  // 3 s at 100 Hz
  // Every logged row is one of the flight's samples, yaw in degrees, to float32 rounding.
  std::set<size_t> seen;
  for (const auto& row : rows) {
    std::optional<size_t> match;
    for (size_t i = 0; i < Flight().samples.size() && !match; ++i) {
      const geometry::Pose4d& o = Flight().samples[i].odometry;
      if (row[0] == static_cast<float>(o.x) && row[1] == static_cast<float>(o.y) && row[2] == static_cast<float>(o.z) &&
          row[3] == static_cast<float>(o.phi * 180.0 / std::numbers::pi)) {
        match = i;
      }
    }
    ASSERT_TRUE(match) << "a logged row is not in the flight: " << row.dump();
    seen.insert(*match);
  }
  EXPECT_GE(seen.size(), 28u);  // 3 s of a 10 Hz flight
}

TEST_F(CrazyflieBridge, CflibFindsTheStateEstimateAsFloatsAndLogsTheFlightsOdometryInDegrees) {
  CheckCflibLogsTheFlight(python_, 6);
}

TEST_F(CrazyflieBridge, CflibAlsoLogsItOverTheVersion1Commands) { CheckCflibLogsTheFlight(python_, 3); }

TEST_F(CrazyflieBridge, UnderJitterAndLossItPublishesTheFlightsOdometryOnTheHostClock) {
  const BridgeRun run = PlayThroughTheBridge("jitter", {"--jitter-ms", "15", "--loss", "0.05", "--seed", "3"});
  const auto& samples = Flight().samples;
  ASSERT_GT(run.start_utime, 0) << "the fake never started playing; see " << run.dir;
  ASSERT_FALSE(run.messages.empty()) << "see " << run.dir << "/bridge.log";
  for (size_t k = 1; k < run.messages.size(); ++k) ASSERT_GT(run.messages[k].utime, run.messages[k - 1].utime) << k;
  // Sample i plays over [t_i, t_i+1) of the flight after start_utime; the bridge's utime
  // of a packet holding it must fall there, to the clock's bound under jitter (2 ms in
  // crazyflie_odometry_test) plus the fake's scheduling and the tick's 1 ms.
  constexpr int64_t kBoundUs = 5'000;
  const int64_t t0 = samples.front().utime;
  size_t found = 0;
  double worst_early_us = 0.0, worst_late_us = 0.0;
  size_t next = 0;
  for (size_t i = 0; i < samples.size(); ++i) {
    const int64_t begin = run.start_utime + (samples[i].utime - t0);
    // The last sample is held for the fake's --linger (0.5 s) after the flight.
    const int64_t end = i + 1 < samples.size() ? run.start_utime + (samples[i + 1].utime - t0) : begin + 500'000;
    bool any = false;
    while (next < run.messages.size() && SameAsFlight(run.messages[next], samples[i]) == false &&
           run.messages[next].utime < begin - kBoundUs) {
      ++next;
    }
    for (size_t k = next; k < run.messages.size() && run.messages[k].utime < end + 50'000; ++k) {
      if (!SameAsFlight(run.messages[k], samples[i])) continue;
      any = true;
      worst_early_us = std::max(worst_early_us, static_cast<double>(begin - run.messages[k].utime));
      worst_late_us = std::max(worst_late_us, static_cast<double>(run.messages[k].utime - end));
    }
    found += any;
  }
  std::cerr << found << " of " << samples.size() << " samples published; " << run.messages.size()
            << " messages; worst early " << worst_early_us << " us, worst late " << worst_late_us << " us; "
            << run.stats.dump() << "\n";
  EXPECT_GE(found, samples.size() * 9 / 10);
  EXPECT_LE(worst_early_us, kBoundUs);
  EXPECT_LE(worst_late_us, kBoundUs);
  EXPECT_GT(run.stats.value("dropped", 0), 0);  // the 5% the fake lost are counted
  EXPECT_EQ(run.stats.value("reboots", -1), 0);
}

TEST_F(CrazyflieBridge, ARebootAndALinkLossLoseOnlyTheSamplesOfTheirGaps) {
  const BridgeRun run = PlayThroughTheBridge("outages", {"--reboot-at", "1.5", "--reboot-downtime", "1",
                                                         "--link-loss-at", "5", "--link-loss-for", "1"});
  const auto& samples = Flight().samples;
  ASSERT_FALSE(run.messages.empty()) << "see " << run.dir << "/bridge.log";
  for (size_t k = 1; k < run.messages.size(); ++k) ASSERT_GT(run.messages[k].utime, run.messages[k - 1].utime) << k;
  EXPECT_EQ(run.stats.value("reboots", 0), 1) << run.stats.dump();
  EXPECT_GE(run.stats.value("link_losses", 0), 2) << run.stats.dump();
  // A gap is the outage plus the bridge's reconnection: the watchdog (0.5 s) notices
  // during the outage, then attempts of at most 1 s each with back-off from 0.1 s: a
  // dead attempt, a back-off and a connection after the outage end: 1.5 s measured on a
  // loaded machine, kReconnectS allowed (sanitizer builds are slower). Samples outside
  // the gaps are all there; those of the outages themselves are not.
  constexpr double kReconnectS = 2.5;
  const std::vector<std::pair<double, double>> outages = {{1.5, 2.5}, {5.0, 6.0}};
  const int64_t t0 = samples.front().utime;
  size_t outside = 0, outside_found = 0, inside_outage_found = 0;
  for (const data::Sample& s : samples) {
    const double t = static_cast<double>(s.utime - t0) * 1e-6;
    bool found = false;
    for (const auto& m : run.messages) found = found || SameAsFlight(m, s);
    bool in_outage = false, in_gap = false;
    for (const auto& [begin, end] : outages) {
      in_outage = in_outage || (t >= begin + 0.1 && t < end - 0.1);
      in_gap = in_gap || (t >= begin - 0.1 && t < end + kReconnectS);
    }
    inside_outage_found += in_outage && found;
    if (in_gap) continue;
    ++outside;
    outside_found += found;
  }
  for (const auto& [begin, end] : outages) {
    // How long after the outage the first of the flight's samples came through again.
    for (const data::Sample& s : samples) {
      const double t = static_cast<double>(s.utime - t0) * 1e-6;
      bool found = false;
      for (const auto& m : run.messages) found = found || SameAsFlight(m, s);
      if (t >= end && found) {
        std::cerr << "outage [" << begin << ", " << end << ") s: samples again " << t - end << " s after its end\n";
        break;
      }
    }
  }
  std::cerr << outside_found << " of " << outside << " samples outside the gaps published; " << run.stats.dump() << "\n";
  EXPECT_EQ(inside_outage_found, 0u);
  EXPECT_GE(outside, 20u);
  EXPECT_EQ(outside_found, outside);
}

TEST_F(CrazyflieBridge, ALogVariableTheDroneLacksIsAnErrorNamingIt) {
  const std::string dir = FreshDir("crazyflie_variables");
  const int port = FreePort();
  ChildProcess fake({testing_cli::NanotuneBinary().string(), "bridge", "crazyflie-sim", "--flight", Flight().path,
                     "--port", std::to_string(port)},
                    dir + "/fake.log");
  ASSERT_TRUE(WaitForFake(dir + "/fake.log", 30));
  const std::string variables =
      "stateEstimate.x,stateEstimate.y,stateEstimate.z,stateEstimate.yaw,kalman.statePX,stateEstimate.vy,"
      "stateEstimate.vz";
  const int rc = testing_cli::RunNanotune("bridge crazyflie --uri udp://127.0.0.1:" + std::to_string(port) +
                                              " --lcm memq:// --variables " + variables,
                                          "/dev/null", dir + "/bridge.log");
  EXPECT_EQ(rc, 2);
  std::ifstream in(dir + "/bridge.log");
  const std::string log((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(log.find("kalman.statePX"), std::string::npos) << log;
}

// Fine-tunes `flight` into `out` with small fixed arguments (seconds, not minutes) and
// the check off: the daemon's check may refuse a candidate from a 30 s flight, and a
// refused candidate is still a model to compare.
int FineTuneSmall(const std::string& flight, const std::string& out, const std::string& log) {
  return testing_cli::RunNanotune("finetune --model " + ShippedModel() + " --flight " + flight + " --out " + out +
                                      " --force --method bn --labels t32+sc128 --epochs 5 --dt 2 --seed 0 "
                                      "--duration 20 --size 80 --gap 8 --threads 2 --no-check",
                                  log, log + ".err");
}

// A model's four outputs on each of a flight's frames.
std::vector<std::array<float, 4>> Predictions(const std::string& model, const data::Flight& flight) {
  nn::Network network(nn::ImportOnnx(model));
  network.set_threads(2);
  nn::Tensor image(nn::Shape{1, 1, 96, 160});
  std::vector<std::array<float, 4>> out;
  for (const data::Sample& s : flight.samples) {
    data::FrameToSample(s.image, 0, &image);
    const nn::Tensor prediction = network.Predict(image);
    const float* p = prediction.sample(0);
    out.push_back({p[0], p[1], p[2], p[3]});
  }
  return out;
}

// `evaluate`'s MAE (the mean of the four outputs' mean absolute errors) on the labelled frames.
double MeanAbsoluteError(const std::vector<std::array<float, 4>>& predictions, const data::Flight& flight) {
  double sum = 0.0;
  int frames = 0;
  for (size_t i = 0; i < flight.samples.size(); ++i) {
    const std::optional<geometry::Pose4d>& label = flight.samples[i].label;
    if (!label) continue;
    const auto& p = predictions[i];
    sum += (std::abs(p[0] - label->x) + std::abs(p[1] - label->y) + std::abs(p[2] - label->z) +
            std::abs(geometry::WrapAngle(p[3] - label->phi))) / 4.0;
    ++frames;
  }
  return frames > 0 ? sum / frames : std::nan("");
}

double LargestDifference(const std::vector<std::array<float, 4>>& a, const std::vector<std::array<float, 4>>& b) {
  double largest = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    for (int k = 0; k < 4; ++k) largest = std::max(largest, static_cast<double>(std::abs(a[i][k] - b[i][k])));
  }
  return largest;
}

// The whole ground station of scripts/ground_station_sim.sh as processes (relay, daemon,
// `bridge crazyflie` on the fake, the flight's frames by `bridge frames-sim`, a signed
// collect), then the collection and the same frames from the flight log itself, each
// fine-tuned by `nanotune finetune` with the same arguments. 30 s of flight in real
// time; about 50 s in all.
TEST_F(CrazyflieBridge, ACollectionThroughTheBridgeFineTunesToTheModelOfTheFlightLogItself) {
  const std::string dir = FreshDir("crazyflie_collection");
  // A field flight at the 4 Hz the daemon collects at: 120 frames, 2 still intervals
  // (14 s) for the t32 and sc(s128) labels.
  constexpr int kSeconds = 30;
  constexpr int kCollectSeconds = kSeconds - 1;  // the collection ends on a frame before the flight does
  constexpr int64_t kFramePeriodUs = 250'000;
  constexpr int kFrameLatencyMs = 15;  // frames-sim's default, said explicitly: the test maps frames by it
  const std::string flight_path = dir + "/flight.lcmlog";
  ASSERT_EQ(testing_cli::RunNanotune("simulate --domain field --duration " + std::to_string(kSeconds) +
                                         " --rate 4 --seed 17 --out " + flight_path,
                                     "/dev/null"),
            0);
  const data::Flight flight = data::ReadFlightLog(flight_path).flight;
  ASSERT_EQ(flight.samples.size(), 120u);
  const std::string key = dir + "/key";
  { std::ofstream(key) << RandomNonce() << RandomNonce() << "\n"; }
  chmod(key.c_str(), 0600);

  const int tcp_port = FreePort(), udp_port = FreePort();
  const std::string url = "tcpq://127.0.0.1:" + std::to_string(tcp_port);
  ChildProcess relay({"java", "-cp", "/usr/share/java/lcm.jar", "lcm.lcm.TCPService", std::to_string(tcp_port)},
                     dir + "/relay.log");
  ASSERT_TRUE(WaitForPort(tcp_port, 30)) << "LCM TCPService did not start; see " << dir << "/relay.log";
  ChildProcess daemon({testing_cli::NanotuneBinary().string(), "daemon", "--model", ShippedModel(), "--lcm", url,
                       "--state-dir", dir + "/state", "--key-file", key, "--threads", "2"},
                      dir + "/daemon.log");
  const std::string command = "command --lcm " + url + " --key-file " + key + " ";
  bool daemon_up = false;
  for (int k = 0; k < 30 && !daemon_up; ++k) {
    daemon_up = testing_cli::RunNanotune(command + "status --timeout 2", "/dev/null") == 0;
  }
  ASSERT_TRUE(daemon_up) << "see " << dir << "/daemon.log";
  ChildProcess fake({testing_cli::NanotuneBinary().string(), "bridge", "crazyflie-sim", "--flight", flight_path,
                     "--port", std::to_string(udp_port)},
                    dir + "/fake.log");
  ASSERT_TRUE(WaitForFake(dir + "/fake.log", 30)) << "see " << dir << "/fake.log";
  int collect_rc = -1;
  std::thread collect([&] {
    collect_rc = testing_cli::RunNanotune(
        command + "collect --args '{\"duration_s\": " + std::to_string(kCollectSeconds) + "}' --timeout 120",
        dir + "/collect.json", dir + "/collect.log");
  });
  // The bridge's log block starts the fake's flight, so it starts once the daemon has
  // answered that it is collecting.
  const auto accepted = [&] {
    std::ifstream in(dir + "/collect.log");
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    return text.find("command: accepted") != std::string::npos;
  };
  for (int k = 0; k < 300 && !accepted(); ++k) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_TRUE(accepted()) << "see " << dir << "/collect.log";
  ChildProcess bridge({testing_cli::NanotuneBinary().string(), "bridge", "crazyflie", "--uri",
                       "udp://127.0.0.1:" + std::to_string(udp_port), "--lcm", url, "--stats", dir + "/stats.json"},
                      dir + "/bridge.log");
  int64_t start_utime = 0;
  for (int k = 0; k < 300 && start_utime == 0; ++k) {
    for (const auto& event : FakeEvents(dir + "/fake.log")) {
      if (event["event"] == "playing") start_utime = event["start_utime"];
    }
    if (start_utime == 0) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_GT(start_utime, 0) << "the bridge never logged; see " << dir << "/bridge.log";
  EXPECT_EQ(testing_cli::RunNanotune("bridge frames-sim --flight " + flight_path + " --lcm " + url +
                                         " --latency-ms " + std::to_string(kFrameLatencyMs) + " --start-utime " +
                                         std::to_string(start_utime),
                                     "/dev/null", dir + "/frames.log"),
            0);
  collect.join();
  EXPECT_EQ(fake.Wait(), 0) << "see " << dir << "/fake.log";
  EXPECT_EQ(bridge.Kill(SIGTERM), 0) << "see " << dir << "/bridge.log";
  EXPECT_EQ(daemon.Kill(SIGTERM), 0) << "see " << dir << "/daemon.log";
  ASSERT_EQ(collect_rc, 0) << "see " << dir << "/collect.log";
  std::ifstream collect_json(dir + "/collect.json");
  const std::string collected_path = nlohmann::json::parse(collect_json)["payload"]["file"];
  const data::FlightLogReadResult collected_read = data::ReadFlightLog(collected_path);
  EXPECT_TRUE(collected_read.issues.empty());
  const data::Flight& collected = collected_read.flight;
  // Every frame of the collection's 29 s, from whichever frame it started at.
  ASSERT_EQ(collected.samples.size(), static_cast<size_t>(kCollectSeconds * 1'000'000 / kFramePeriodUs + 1));

  // Frame i went out stamped start_utime + its offset in the flight + the latency: so
  // each collected frame is one of the flight's, with the same image and motion capture
  // (labels); only its odometry came another way, through cflib and the tick clock.
  // The drone logs x, y, z as float32: they must arrive as the flight's values rounded
  // to float32, exactly (half an ulp: <= 2.4e-7 m below 4 m). Yaw is logged in degrees
  // as float32: half an ulp at |yaw| <= 180 deg is 2^-17 deg = 1.33e-7 rad; 1.4e-7 rad
  // allows the double arithmetic back to radians. The field flight's odometry moves
  // about 0.2 m and 0.12 rad per 250 ms frame, so the odometry of the next or the
  // previous frame (a clock a frame off), or a yaw in degrees, is 1e5 times outside.
  // (The fake holds each 4 Hz sample for its 250 ms and a frame arrives 15 ms after its
  // sample starts, so odometry stamped up to 15 ms late or 235 ms early still pairs the
  // right sample here; the clock's own 5 ms bound is UnderJitterAndLoss...'s.)
  constexpr double kYawBoundRad = 1.4e-7;
  std::map<int64_t, size_t> flight_index;  // offset from the first frame -> index
  for (size_t i = 0; i < flight.samples.size(); ++i) {
    flight_index[flight.samples[i].utime - flight.samples.front().utime] = i;
  }
  data::Flight same_frames;  // the flight log's own samples of the collected frames
  same_frames.name = "flight";
  double worst_position_m = 0.0, worst_yaw_rad = 0.0;
  int odometry_mismatches = 0;
  std::string first_mismatch;
  for (const data::Sample& c : collected.samples) {
    const auto it = flight_index.find(c.utime - start_utime - kFrameLatencyMs * 1000);
    ASSERT_NE(it, flight_index.end()) << "collected frame at " << c.utime << " is at no frame's time";
    const data::Sample& f = flight.samples[it->second];
    ASSERT_EQ(cv::norm(c.image, f.image, cv::NORM_INF), 0.0) << "frame " << it->second;
    ASSERT_TRUE(c.label && f.label) << "frame " << it->second;
    ASSERT_TRUE(c.label->x == f.label->x && c.label->y == f.label->y && c.label->z == f.label->z &&
                c.label->phi == f.label->phi)
        << "frame " << it->second;
    const geometry::Pose4d& got = c.odometry;
    const geometry::Pose4d& want = f.odometry;
    const double yaw_error = std::abs(geometry::WrapAngle(got.phi - want.phi));
    worst_position_m = std::max({worst_position_m, std::abs(got.x - want.x), std::abs(got.y - want.y),
                                 std::abs(got.z - want.z)});
    worst_yaw_rad = std::max(worst_yaw_rad, yaw_error);
    const auto f32 = [](double v) { return static_cast<double>(static_cast<float>(v)); };
    if (got.x != f32(want.x) || got.y != f32(want.y) || got.z != f32(want.z) || yaw_error > kYawBoundRad) {
      if (odometry_mismatches++ == 0) {
        first_mismatch = "frame " + std::to_string(it->second) + ": collected (" + std::to_string(got.x) + ", " +
                         std::to_string(got.y) + ", " + std::to_string(got.z) + ", " + std::to_string(got.phi) +
                         "), flight (" + std::to_string(want.x) + ", " + std::to_string(want.y) + ", " +
                         std::to_string(want.z) + ", " + std::to_string(want.phi) + ")";
      }
    }
    same_frames.samples.push_back(f);
  }
  EXPECT_EQ(odometry_mismatches, 0) << "of " << collected.samples.size() << " frames; the first: " << first_mismatch;
  const std::string same_frames_path = dir + "/flight_same_frames.lcmlog";
  data::WriteFlightLog(same_frames, same_frames_path);

  const std::string tuned_collected = dir + "/collected.onnx", tuned_flight = dir + "/flight.onnx";
  ASSERT_EQ(FineTuneSmall(collected_path, tuned_collected, dir + "/finetune_collected.log"), 0)
      << "see " << dir << "/finetune_collected.log.err";
  ASSERT_EQ(FineTuneSmall(same_frames_path, tuned_flight, dir + "/finetune_flight.log"), 0)
      << "see " << dir << "/finetune_flight.log.err";
  const auto from_collection = Predictions(tuned_collected, flight);
  const auto from_flight = Predictions(tuned_flight, flight);
  const auto base = Predictions(ShippedModel(), flight);
  const double output_difference = LargestDifference(from_collection, from_flight);
  const double mae_collected = MeanAbsoluteError(from_collection, flight);
  const double mae_flight = MeanAbsoluteError(from_flight, flight);
  std::cerr << std::setprecision(9) << collected.samples.size() << " frames collected from "
            << (collected.samples.front().utime - start_utime) * 1e-6 << " s; odometry off by at most "
            << worst_position_m << " m and " << worst_yaw_rad << " rad; MAE on the flight " << mae_collected
            << " fine-tuned on the collection, " << mae_flight << " on the flight log (difference "
            << std::abs(mae_collected - mae_flight) << "), base "
            << MeanAbsoluteError(base, flight) << "; outputs differ by at most " << output_difference
            << " (the fine-tune moved them by up to " << LargestDifference(base, from_flight) << ")\n";
  // Same frames, labels, times, seed and threads (so the same segment, batches and
  // augmentation): the one difference in the fine-tunes' inputs is the odometry's
  // float32 rounding above, which moves the state-consistency targets (relative poses
  // over 2 s) by <= 5e-7 m / 3e-7 rad, 1e-6 of their size. 5 epochs of batch-norm
  // fine-tuning carry that into the outputs with a gain of order 1-10 (measured:
  // 8.3e-7 and 1.7e-6 in two runs for 2.3e-7 m, 3.6 and 7.3); 1e-5 allows a gain of
  // 40 and is the bound on any output, and so on the MAE, 1-Lipschitz in them. The smallest wrong mapping, a clock a frame
  // off, moved the outputs by 0.058 and the MAE by 1.5e-3; a yaw in degrees, by 1.1
  // and 0.12 (both tried).
  constexpr double kOutputBound = 1e-5;
  EXPECT_LE(output_difference, kOutputBound);
  EXPECT_LE(std::abs(mae_collected - mae_flight), kOutputBound);
}

}  // namespace
}  // namespace nanotune::services
