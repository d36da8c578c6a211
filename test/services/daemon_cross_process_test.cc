// The daemon as users run it: separate processes on a tcpq:// bus (LCM's Java
// TCPService relay, started and stopped here), flights replayed by lcm-logplayer,
// driven by `nanotune command` with a signed key. One self-supervised cycle
// (collect 128 s, fine-tune t32+sc128, swap) must lower the MAE on the rest of the
// flight; a SIGKILL in the middle of a fine-tune must leave the last good model and
// the collected log intact for the restarted daemon.
#include <sys/stat.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "test/common/cli_runner.h"
#include "test/services/daemon_test_util.h"
#include "test/services/process_util.h"

namespace nanotune::services {
namespace {

using namespace services::testing;
namespace fs = std::filesystem;

// Listens on the bus from a thread of its own.
class BusListener {
 public:
  explicit BusListener(const std::string& url) : lcm_(url), listener_(lcm_) {
    thread_ = std::thread([this] {
      while (!stop_) lcm_.handleTimeout(50);
    });
  }
  ~BusListener() {
    stop_ = true;
    thread_.join();
  }
  Listener& listener() { return listener_; }
  bool good() { return lcm_.good(); }

 private:
  lcm::LCM lcm_;
  Listener listener_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

bool WaitFor(const std::function<bool()>& condition, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

std::string FileSha256(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string bytes = buffer.str();
  return Sha256Hex(bytes.data(), bytes.size());
}

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// LCM's Java TCPService relay on 127.0.0.1:port.
std::vector<std::string> RelayArgv(int port) {
  return {"java", "-cp", "/usr/share/java/lcm.jar", "lcm.lcm.TCPService", std::to_string(port)};
}

// A fresh owner-only key file at `path`; returns the key.
std::string WriteKeyFile(const std::string& path) {
  const std::string key = RandomNonce() + RandomNonce();
  { std::ofstream(path) << key << "\n"; }
  chmod(path.c_str(), 0600);
  return key;
}

double MeanAbsError(const geometry::Pose4d& p, const geometry::Pose4d& label) {
  return (std::abs(p.x - label.x) + std::abs(p.y - label.y) + std::abs(p.z - label.z) +
          std::abs(geometry::WrapAngle(p.phi - label.phi))) / 4.0;
}

TEST(DaemonCrossProcess, CommandDrivenCycleLowersTheMaeAndSurvivesASigkill) {
  ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary()))
      << testing_cli::NanotuneBinary() << " is missing: build the nanotune target";
  const std::string dir = FreshDir("cross");
  const std::string key = dir + "/key";
  WriteKeyFile(key);

  // A field flight: the first 130 s are played for the collection, the rest after the swap.
  const data::Flight flight = ShortFlight(sim::Domain::kField, 200, 41, sim::FlightSpec{}.start_utime, 1);
  data::Flight first, rest;
  first.name = "first";
  rest.name = "rest";
  for (const data::Sample& s : flight.samples) {
    ((s.utime - flight.samples.front().utime) < 130'000'000 ? first : rest).samples.push_back(s);
  }
  WriteFlightLog(first, dir + "/first.lcmlog");
  WriteFlightLog(rest, dir + "/rest.lcmlog");

  const int port = FreePort();
  const std::string url = "tcpq://127.0.0.1:" + std::to_string(port);
  ChildProcess relay(RelayArgv(port), dir + "/relay.log");
  ASSERT_TRUE(WaitForPort(port, 30)) << "LCM TCPService did not start; see " << dir << "/relay.log";
  BusListener bus(url);
  ASSERT_TRUE(bus.good());
  Listener& listener = bus.listener();

  const std::vector<std::string> daemon_argv = {
      testing_cli::NanotuneBinary().string(), "daemon", "--model", ShippedModel(), "--lcm", url,
      "--state-dir", dir + "/state", "--key-file", key, "--threads", "2"};
  auto daemon = std::make_unique<ChildProcess>(daemon_argv, dir + "/daemon.log");
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().utime != 0; }, 30)) << "no status; see daemon.log";
  const std::string base_id = listener.last_status().model_id;
  const std::string command_prefix = "command --lcm " + url + " --key-file " + key + " ";

  // Collect 128 s while the first part plays.
  int collect_rc = -1;
  std::thread collect([&] {
    collect_rc = testing_cli::RunNanotune(
        command_prefix + "collect --args '{\"duration_s\": 128}' --timeout 300", dir + "/collect.json",
        dir + "/collect.log");
  });
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().state == "collecting"; }, 30));
  ChildProcess player({"lcm-logplayer", "-s", "8", "-l", url, dir + "/first.lcmlog"}, dir + "/player.log");
  EXPECT_EQ(player.Wait(), 0);
  collect.join();
  ASSERT_EQ(collect_rc, 0) << "see " << dir << "/collect.log";
  const std::string collected = ReadJson(dir + "/collect.json")["payload"]["file"];
  const data::FlightLogReadResult collected_read = data::ReadFlightLog(collected);
  EXPECT_TRUE(collected_read.issues.empty());
  EXPECT_GE(collected_read.flight.samples.size(), 500u);  // 128 s at 4 Hz, less any frame the relay lost
  const std::string collected_sha = FileSha256(collected);

  ASSERT_EQ(testing_cli::RunNanotune(command_prefix +
                                         "finetune --args '{\"method\": \"bn\", \"labels\": \"t32+sc128\", \"epochs\": 12, \"dt\": 2}' "
                                         "--timeout 900",
                                     dir + "/finetune.json", dir + "/finetune.log"),
            0)
      << "see " << dir << "/finetune.log";
  EXPECT_TRUE(ReadJson(dir + "/finetune.json")["payload"]["passed"].get<bool>());
  ASSERT_EQ(testing_cli::RunNanotune(command_prefix + "swap", dir + "/swap.json", dir + "/swap.log"), 0);
  const std::string tuned_id = ReadJson(dir + "/swap.json")["payload"]["model_id"];
  EXPECT_NE(tuned_id, base_id);

  // The rest of the flight with the swapped model, against the base model on the same frames.
  // Played at 8 frames/s, a rate the AI-deck streams at: the daemon answers frames in order and
  // drops what arrives while its queue is full, and under ASan on a shared CI core 32 frames/s
  // left a sixth of them unanswered.
  ChildProcess rest_player({"lcm-logplayer", "-s", "2", "-l", url, dir + "/rest.lcmlog"}, dir + "/player.log");
  EXPECT_EQ(rest_player.Wait(), 0);
  const int64_t last_utime = rest.samples.back().utime;
  WaitFor([&] { return !listener.poses().empty() && listener.poses().back().utime >= last_utime; }, 30);
  std::map<int64_t, const data::Sample*> by_utime;
  for (const auto& s : rest.samples) by_utime[s.utime] = &s;
  nn::Network base(nn::ImportOnnx(ShippedModel()));
  nn::Tensor image(nn::Shape{1, 1, 96, 160});
  double before = 0.0, after = 0.0;
  int frames = 0;
  for (const auto& pose : listener.poses()) {
    auto it = by_utime.find(pose.utime);
    if (it == by_utime.end() || pose.model_id != tuned_id) continue;
    data::FrameToSample(it->second->image, 0, &image);
    const nn::Tensor out = base.Predict(image);
    const float* p = out.sample(0);
    before += MeanAbsError({p[0], p[1], p[2], p[3]}, *it->second->label);
    after += MeanAbsError({pose.x, pose.y, pose.z, pose.phi}, *it->second->label);
    ++frames;
  }
  ASSERT_GE(frames, static_cast<int>(rest.samples.size() * 9 / 10));
  before /= frames;
  after /= frames;
  std::cerr << "MAE on the rest of the flight: base " << before << ", fine-tuned " << after << " (" << frames
            << " frames)\n";
  EXPECT_LT(after, before);

  // SIGKILL in the middle of a fine-tune, then a restart.
  ChildProcess second({testing_cli::NanotuneBinary().string(), "command", "--lcm", url, "--key-file", key, "finetune",
                       "--args", R"({"labels": "t32+sc128", "epochs": 50, "dt": 2})", "--timeout", "600"},
                      dir + "/second.log");
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().state == "finetuning"; }, 30));
  std::this_thread::sleep_for(std::chrono::seconds(2));
  EXPECT_EQ(daemon->Kill(SIGKILL), 128 + SIGKILL);
  second.Kill(SIGTERM);
  const int64_t restart = WallClockUs();
  daemon = std::make_unique<ChildProcess>(daemon_argv, dir + "/daemon.log");
  // The relay keeps nothing: a command is only heard once the daemon is listening.
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().utime > restart; }, 30));
  ASSERT_EQ(testing_cli::RunNanotune(command_prefix + "status --timeout 30", dir + "/status.json", dir + "/status.log"), 0);
  const nlohmann::json status = ReadJson(dir + "/status.json");
  EXPECT_EQ(status["model_id"], tuned_id);
  EXPECT_TRUE(status["payload"]["store_problems"].empty());
  EXPECT_EQ(FileSha256(collected), collected_sha);
  EXPECT_EQ(data::ReadFlightLog(collected).flight.samples.size(), collected_read.flight.samples.size());
  EXPECT_EQ(daemon->Kill(SIGTERM), 0);  // a clean stop on SIGTERM
  // The relay goes last, after the bus listener (LCM 1.3.1's tcpq client aborts in
  // select() when its relay disappears under it).
}

int CountEvents(const std::string& journal, const std::string& event) {
  const nlohmann::json read = ReadJson(journal);
  int n = 0;
  for (const auto& e : read["events"]) n += e.value("event", std::string()) == event;
  return n;
}

TEST(DaemonCrossProcess, ACommandReplayedAfterASigkillAndARestartIsRefused) {
  ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary() << " is missing";
  const std::string dir = FreshDir("restart_replay");
  const std::string key_path = dir + "/key";
  const std::string key = WriteKeyFile(key_path);
  const int port = FreePort();
  const std::string url = "tcpq://127.0.0.1:" + std::to_string(port);
  ChildProcess relay(RelayArgv(port), dir + "/relay.log");
  ASSERT_TRUE(WaitForPort(port, 30)) << "LCM TCPService did not start; see " << dir << "/relay.log";
  BusListener bus(url);
  lcm::LCM publisher(url);
  ASSERT_TRUE(bus.good() && publisher.good());
  Listener& listener = bus.listener();
  const std::vector<std::string> daemon_argv = {
      testing_cli::NanotuneBinary().string(), "daemon", "--model", ShippedModel(), "--lcm", url,
      "--state-dir", dir + "/state", "--key-file", key_path, "--threads", "1"};
  auto daemon = std::make_unique<ChildProcess>(daemon_argv, dir + "/daemon.log");
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().utime != 0; }, 30)) << "no status; see daemon.log";

  // A genuine signed collect, as an attacker on the bus would capture it.
  const auto collect = MakeCommand("collect", R"({"duration_s": 5})", key);
  publisher.publish("NANOTUNE_COMMAND", &collect);
  ASSERT_TRUE(WaitFor([&] { return !listener.SignedAnswers(collect.nonce).empty(); }, 30));
  EXPECT_EQ(listener.SignedAnswers(collect.nonce)[0].state, "accepted");
  EXPECT_EQ(daemon->Kill(SIGKILL), 128 + SIGKILL);

  const int64_t restart = WallClockUs();
  daemon = std::make_unique<ChildProcess>(daemon_argv, dir + "/daemon.log");
  ASSERT_TRUE(WaitFor([&] { return listener.last_status().utime > restart; }, 30));
  publisher.publish("NANOTUNE_COMMAND", &collect);  // well inside the 30 s window
  ASSERT_EQ(testing_cli::RunNanotune("command --lcm " + url + " --key-file " + key_path + " status --timeout 30",
                                     dir + "/status.json", dir + "/status.log"),
            0)
      << "see " << dir << "/status.log";
  const nlohmann::json status = ReadJson(dir + "/status.json");
  EXPECT_EQ(status["payload"]["rejects"].value("replayed_command", 0), 1) << status.dump();
  EXPECT_EQ(status["payload"]["state"], "idle");
  EXPECT_EQ(listener.SignedAnswers(collect.nonce).size(), 1u);  // the replay got no answer
  EXPECT_EQ(daemon->Kill(SIGTERM), 0);
  EXPECT_EQ(CountEvents(dir + "/state/journal.json", "collection_start"), 1);
}

// The tcpq relay going away: the daemon waits for it (LCM connects again when the
// daemon publishes) and serves on when it is back; when it stays away past
// bus_reconnect_s the daemon stops cleanly, exits kExitBusLost, and the collection
// it was writing is complete on disk. (This process only publishes: a handling
// tcpq client of LCM 1.3.1 aborts when its relay goes.)
TEST(DaemonCrossProcess, ALostRelayIsWaitedForAndAtLastEndsTheDaemonCleanly) {
  ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary() << " is missing";
  const std::string dir = FreshDir("relay_lost");
  const std::string key = dir + "/key";
  WriteKeyFile(key);
  fs::create_directories(dir + "/state");
  { std::ofstream(dir + "/state/daemon.json") << R"({"bus_reconnect_s": 3})"; }
  const int port = FreePort();
  const std::string url = "tcpq://127.0.0.1:" + std::to_string(port);
  const std::vector<std::string> relay_argv = RelayArgv(port);
  auto relay = std::make_unique<ChildProcess>(relay_argv, dir + "/relay.log");
  ASSERT_TRUE(WaitForPort(port, 30)) << "LCM TCPService did not start; see " << dir << "/relay.log";
  ChildProcess daemon({testing_cli::NanotuneBinary().string(), "daemon", "--model", ShippedModel(), "--lcm", url,
                       "--state-dir", dir + "/state", "--key-file", key, "--threads", "1"},
                      dir + "/daemon.log");
  const std::string command = "command --lcm " + url + " --key-file " + key + " ";
  ASSERT_TRUE(WaitFor([&] { return testing_cli::RunNanotune(command + "status --timeout 2", dir + "/s.json") == 0; },
                      60));

  // The relay restarts: the daemon is heard again, and starts a collection.
  relay->Kill(SIGKILL);
  relay = std::make_unique<ChildProcess>(relay_argv, dir + "/relay.log");
  ASSERT_TRUE(WaitForPort(port, 30));
  ASSERT_TRUE(WaitFor([&] { return testing_cli::RunNanotune(command + "status --timeout 2", dir + "/s.json") == 0; },
                      30))
      << "no answer after the relay came back; see " << dir << "/daemon.log";
  EXPECT_EQ(testing_cli::RunNanotune(command + "collect --args '{\"duration_s\": 100, \"rate_hz\": 0}' --timeout 2",
                                     dir + "/collect.json", dir + "/collect.log"),
            3);  // accepted, not done within 2 s
  const data::Flight flight = ShortFlight(sim::Domain::kSim, 3, 5, WallClockUs());
  {
    lcm::LCM publisher(url);
    ASSERT_TRUE(publisher.good());
    for (size_t k = 0; k < flight.samples.size(); ++k) {
      PublishSample(publisher, flight.samples[k], static_cast<int64_t>(k));
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // the I/O thread writes them
  }

  // The relay goes for good: a clean stop with the documented status.
  relay->Kill(SIGKILL);
  EXPECT_EQ(daemon.Wait(), kExitBusLost) << "see " << dir << "/daemon.log";
  const nlohmann::json journal = ReadJson(dir + "/state/journal.json");
  std::string file;
  for (const auto& e : journal["events"]) {
    if (e.value("event", std::string()) == "collection_done") {
      EXPECT_TRUE(e.value("stopped", false));
      file = e.value("file", std::string());
    }
  }
  ASSERT_FALSE(file.empty()) << "no collection_done in the journal";
  const data::FlightLogReadResult read = data::ReadFlightLog(dir + "/state/" + file);
  EXPECT_TRUE(read.issues.empty());
  // Every frame but the last (completed only by a later frame) was collected.
  EXPECT_EQ(read.flight.samples.size(), flight.samples.size() - 1);
}

TEST(DaemonCrossProcess, InsecureCommandsRefuseAUrlBeyondThisHostUnlessTold) {
  ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary() << " is missing";
  const std::string dir = FreshDir("insecure_remote");
  const std::string args = "daemon --model " + ShippedModel() + " --state-dir " + dir +
                           "/state --insecure-commands --lcm 'udpm://239.255.76.67:7667?ttl=1'";
  EXPECT_EQ(testing_cli::RunNanotune(args, dir + "/out", dir + "/err"), 1);
  std::ifstream err(dir + "/err");
  const std::string message((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
  EXPECT_NE(message.find("--insecure-beyond-this-host"), std::string::npos) << message;
  EXPECT_FALSE(fs::exists(dir + "/state"));  // refused before anything was touched
}

}  // namespace
}  // namespace nanotune::services
