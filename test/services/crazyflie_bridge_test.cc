// `nanotune bridge crazyflie` and `bridge crazyflie-sim` end to end, as processes over
// loopback: Bitcraze's cflib (pip, in a venv this test makes once under the build tree)
// connects to the fake Crazyflie over udp://, and the bridge publishes odometry_t on a
// tcpq:// bus (LCM's Java TCPService) that the test reads. The fake plays a simulated
// flight in real time, so each test takes the flight's 10 s.
#include <sys/file.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <mutex>
#include <numbers>
#include <optional>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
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

}  // namespace
}  // namespace nanotune::services
