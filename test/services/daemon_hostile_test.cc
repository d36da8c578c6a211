// Hostile input to the in-process daemon: every bad message is counted by cause and
// never becomes a pose; forged, stale, replayed and unsigned commands are rejected;
// the daemon refuses to start with a key others can read, or without a key.
#include <sys/stat.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <thread>

#include <nlohmann/json.hpp>

#include <gtest/gtest.h>

#include "services/model_store.h"
#include "core/nn/model_spec.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

using namespace services::testing;

const char* kKey = "a shared secret of more than sixteen bytes";

std::string WriteKey(const std::string& dir, mode_t mode) {
  const std::string path = dir + "/key";
  { std::ofstream(path) << kKey << "\n"; }
  chmod(path.c_str(), mode);
  return path;
}

// A daemon on DIR/state that takes only commands signed under kKey.
DaemonOptions KeyedOptions(const std::string& dir) {
  DaemonOptions options = InsecureOptions(dir + "/state");
  options.insecure_commands = false;
  options.key_file = WriteKey(dir, 0600);
  return options;
}

int64_t Count(const nanotune_msgs::daemon_status_t& status, const std::string& cause) {
  for (int k = 0; k < status.num_rejects; ++k) {
    if (status.reject_causes[k] == cause) return status.reject_counts[k];
  }
  return 0;
}

TEST(DaemonHostile, BadMessagesAreCountedByCauseAndNeverGivePoses) {
  const data::Flight flight = ShortFlight(sim::Domain::kSim, 1.0, 5, 1'700'000'000'000'000);
  ASSERT_GE(flight.samples.size(), 3u);
  const std::string dir = FreshDir("hostile");
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(KeyedOptions(dir), &lcm);
  daemon.Start();

  PublishSample(lcm, flight.samples[0], 0);
  const std::vector<uint8_t> frame = data::EncodeMessage(data::FrameMessage(flight.samples[1].image, flight.samples[1].utime, 1));
  lcm.publish("NANOTUNE_CAMERA", frame.data(), static_cast<unsigned>(frame.size() - 10));  // truncated
  std::vector<uint8_t> longer = frame;
  longer.resize(frame.size() + 100, 0);
  lcm.publish("NANOTUNE_CAMERA", longer.data(), static_cast<unsigned>(longer.size()));  // oversized
  nanotune_msgs::odometry_t odometry{};
  odometry.utime = flight.samples[1].utime;
  lcm.publish("NANOTUNE_CAMERA", &odometry);  // wrong fingerprint
  odometry.x = std::nan("");
  lcm.publish("NANOTUNE_ODOMETRY", &odometry);  // NaN
  cv::Mat small(48, 80, CV_8UC1, cv::Scalar(3));
  nanotune_msgs::image_t wrong = data::FrameMessage(small, flight.samples[1].utime, 1);
  lcm.publish("NANOTUNE_CAMERA", &wrong);  // wrong format
  nanotune_msgs::image_t again = data::FrameMessage(flight.samples[0].image, flight.samples[0].utime, 0);
  lcm.publish("NANOTUNE_CAMERA", &again);  // time going backwards
  lcm.publish("NANOTUNE_COMMAND", frame.data(), 7);  // an undecodable command
  PublishSample(lcm, flight.samples[1], 1);

  // Commands: a good one, its replay, a forged, a stale and an unsigned one.
  auto good = MakeCommand("status", "{}", kKey);
  lcm.publish("NANOTUNE_COMMAND", &good);
  lcm.publish("NANOTUNE_COMMAND", &good);
  auto forged = MakeCommand("swap", "{}", "not the daemon's key at all");
  lcm.publish("NANOTUNE_COMMAND", &forged);
  auto stale = MakeCommand("status", "{}");
  stale.utime -= 120'000'000;
  SignCommand(stale, kKey);
  lcm.publish("NANOTUNE_COMMAND", &stale);
  auto unsigned_command = MakeCommand("status", "{}");
  lcm.publish("NANOTUNE_COMMAND", &unsigned_command);
  auto tampered = MakeCommand("collect", R"({"duration_s": 1})", kKey);
  tampered.args_json = R"({"duration_s": 1000})";
  lcm.publish("NANOTUNE_COMMAND", &tampered);
  auto last = MakeCommand("status", "{}", kKey);
  lcm.publish("NANOTUNE_COMMAND", &last);

  const auto answer = listener.WaitAnswer(last.nonce);
  ASSERT_TRUE(answer);
  ASSERT_TRUE(listener.WaitPoses(2));
  daemon.Stop();
  EXPECT_EQ(answer->answer_state, "done");
  EXPECT_FALSE(answer->insecure_commands);
  EXPECT_EQ(Count(*answer, "truncated"), 2);  // the frame and the command
  EXPECT_EQ(Count(*answer, "oversized"), 1);
  EXPECT_EQ(Count(*answer, "wrong_fingerprint"), 1);
  EXPECT_EQ(Count(*answer, "not_finite"), 1);
  EXPECT_EQ(Count(*answer, "wrong_format"), 1);
  EXPECT_EQ(Count(*answer, "time_backwards"), 1);
  EXPECT_EQ(Count(*answer, "replayed_command"), 1);
  EXPECT_EQ(Count(*answer, "bad_tag"), 2);
  EXPECT_EQ(Count(*answer, "stale_command"), 1);
  EXPECT_EQ(Count(*answer, "unsigned_command"), 1);

  // Exactly the two good frames gave poses (the answer was sent after every frame above).
  const auto poses = listener.poses();
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[0].utime, flight.samples[0].utime);
  EXPECT_EQ(poses[1].utime, flight.samples[1].utime);
  // Only what verified is answered: the command once (not its replay); nothing that
  // failed its tag, its window or its nonce.
  const auto good_answers = listener.Answers(good.nonce);
  ASSERT_EQ(good_answers.size(), 1u);
  EXPECT_EQ(good_answers[0].answer_state, "done");
  EXPECT_TRUE(listener.Answers(forged.nonce).empty());
  EXPECT_TRUE(listener.Answers(stale.nonce).empty());
  EXPECT_TRUE(listener.Answers(unsigned_command.nonce).empty());
  EXPECT_TRUE(listener.Answers(tampered.nonce).empty());
}

TEST(DaemonHostile, CopiesOfACommandUnderItsNonceGetNoAnswerAndTheAnswerIsSigned) {
  const std::string dir = FreshDir("copies");
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(KeyedOptions(dir), &lcm);
  daemon.Start();
  // The operator's collect, then what an attacker on the bus publishes while the
  // operator waits: the same bytes, and the same command with its tag zeroed.
  const auto collect = MakeCommand("collect", R"({"duration_s": 60})", kKey);
  lcm.publish("NANOTUNE_COMMAND", &collect);
  lcm.publish("NANOTUNE_COMMAND", &collect);
  auto zeroed = collect;
  std::fill(zeroed.tag.begin(), zeroed.tag.end(), 0);
  lcm.publish("NANOTUNE_COMMAND", &zeroed);
  auto stripped = collect;
  stripped.tag_size = 0;
  stripped.tag.clear();
  lcm.publish("NANOTUNE_COMMAND", &stripped);
  const auto last = MakeCommand("status", "{}", kKey);
  lcm.publish("NANOTUNE_COMMAND", &last);
  const auto status = listener.WaitAnswer(last.nonce);
  ASSERT_TRUE(status);
  ASSERT_TRUE(listener.WaitSignedAnswers(last.nonce, 1));
  daemon.Stop();

  const auto answers = listener.SignedAnswers(collect.nonce);
  ASSERT_EQ(answers.size(), 1u);
  EXPECT_EQ(answers[0].state, "accepted");
  EXPECT_TRUE(AnswerVerifies(answers[0], std::string(kKey)));
  EXPECT_FALSE(AnswerVerifies(answers[0], std::string(kKey) + "x"));
  EXPECT_EQ(listener.Answers(collect.nonce).size(), 1u);  // the status channel's copy of it
  EXPECT_EQ(Count(*status, "replayed_command"), 1);
  EXPECT_EQ(Count(*status, "bad_tag"), 1);
  EXPECT_EQ(Count(*status, "unsigned_command"), 1);
}

// Publishes frames (with odometry at the same utime) `step_us` apart from `utime0`, one
// every 20 ms of real time, reusing the flight's images.
void PublishStream(lcm::LCM& lcm, const data::Flight& flight, int64_t utime0, int count) {
  for (int k = 0; k < count; ++k) {
    data::Sample sample = flight.samples[k % flight.samples.size()];
    sample.utime = utime0 + k * 20'000;
    sample.drone_truth.reset();
    sample.subject_truth.reset();
    PublishSample(lcm, sample, k);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

TEST(DaemonHostile, OneFarFutureFrameStopsTheCameraForAboutASecondOnly) {
  const data::Flight flight = ShortFlight(sim::Domain::kSim, 2.0, 5, 1'700'000'000'000'000);
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(InsecureOptions(FreshDir("future") + "/state"), &lcm);
  daemon.Start();
  // Frames and odometry at the ends of the int64 range, then at 2^53 (a valid utime,
  // and the first the guard sees), then the real stream.
  for (const int64_t utime : {std::numeric_limits<int64_t>::max(), std::numeric_limits<int64_t>::min(),
                              kMaxMessageUtime}) {
    nanotune_msgs::image_t frame = data::FrameMessage(flight.samples[0].image, utime, 0);
    lcm.publish("NANOTUNE_CAMERA", &frame);
    nanotune_msgs::odometry_t odometry = data::OdometryMessage(utime, flight.samples[0].odometry);
    lcm.publish("NANOTUNE_ODOMETRY", &odometry);
  }
  constexpr int kFrames = 100;  // 2 s at 50 Hz
  PublishStream(lcm, flight, 1'700'000'000'000'000, kFrames);
  ASSERT_TRUE(listener.WaitPoses(20, 10.0)) << listener.poses().size() << " poses";
  const int64_t last_utime = 1'700'000'000'000'000 + (kFrames - 1) * 20'000;
  for (int k = 0; k < 100 && listener.poses().back().utime != last_utime; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  daemon.Stop();
  const auto poses = listener.poses();
  // The 2^53 frame's pose, then every frame from about a second into the stream on.
  ASSERT_GE(poses.size(), 2u);
  EXPECT_EQ(poses.front().utime, kMaxMessageUtime);
  EXPECT_EQ(poses.back().utime, last_utime);
  EXPECT_GE(poses.size(), static_cast<size_t>(kFrames / 4));
  EXPECT_EQ(daemon.rejects().count(RejectCause::kWrongFormat), 4);  // the int64 ends, frame and odometry
  EXPECT_GT(daemon.rejects().count(RejectCause::kTimeBackwards), 0);
}

TEST(DaemonHostile, SaveAndFinetuneReachOnlyIntoTheStateDirectory) {
  const std::string dir = FreshDir("confined");
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(InsecureOptions(dir + "/state"), &lcm);
  daemon.Start();
  auto send = [&](const std::string& name, const std::string& args) {
    auto command = MakeCommand(name, args);
    lcm.publish("NANOTUNE_COMMAND", &command);
    auto answer = listener.WaitAnswer(command.nonce);
    EXPECT_TRUE(answer) << name << " " << args;
    return answer.value_or(nanotune_msgs::daemon_status_t{});
  };
  const std::string outside = dir + "/outside.onnx";
  auto answer = send("save", nlohmann::json({{"path", outside}}).dump());
  EXPECT_EQ(answer.answer_state, "rejected");
  EXPECT_NE(answer.answer_message.find("\"name\""), std::string::npos) << answer.answer_message;
  EXPECT_FALSE(std::filesystem::exists(outside));
  for (const std::string bad : {"../outside.onnx", "/tmp/x.onnx", ".hidden.onnx", "a/b.onnx", ""}) {
    answer = send("save", nlohmann::json({{"name", bad}}).dump());
    EXPECT_EQ(answer.answer_state, "rejected") << bad;
    EXPECT_NE(answer.answer_message.find("\"" + bad + "\""), std::string::npos) << answer.answer_message;
  }
  EXPECT_FALSE(std::filesystem::exists(outside));
  answer = send("save", R"({"name": "mine.onnx"})");
  EXPECT_EQ(answer.answer_state, "done") << answer.answer_message;
  EXPECT_TRUE(std::filesystem::is_regular_file(dir + "/state/exports/mine.onnx"));
  for (const std::string bad : {"/etc/passwd", "../journal.json", "missing.lcmlog"}) {
    answer = send("finetune", nlohmann::json({{"collection", bad}}).dump());
    EXPECT_EQ(answer.answer_state, "rejected") << bad;
    EXPECT_NE(answer.answer_message.find("\"" + bad + "\""), std::string::npos) << answer.answer_message;
  }
  daemon.Stop();
}

TEST(DaemonHostile, CollectionsAreBoundedByDurationAndFreeDisk) {
  const std::string dir = FreshDir("bounded");
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  DaemonOptions options = InsecureOptions(dir + "/state");
  options.max_collect_duration_s = 10;
  options.min_free_disk_mb = 1e12;  // more than any disk
  Daemon daemon(options, &lcm);
  daemon.Start();
  auto too_long = MakeCommand("collect", R"({"duration_s": 11})");
  lcm.publish("NANOTUNE_COMMAND", &too_long);
  auto answer = listener.WaitAnswer(too_long.nonce);
  ASSERT_TRUE(answer);
  EXPECT_EQ(answer->answer_state, "rejected");
  EXPECT_NE(answer->answer_message.find("max_collect_duration_s"), std::string::npos) << answer->answer_message;
  auto no_disk = MakeCommand("collect", R"({"duration_s": 5})");
  lcm.publish("NANOTUNE_COMMAND", &no_disk);
  answer = listener.WaitAnswer(no_disk.nonce);
  ASSERT_TRUE(answer);
  EXPECT_EQ(answer->answer_state, "rejected");
  EXPECT_NE(answer->answer_message.find("min_free_disk_mb"), std::string::npos) << answer->answer_message;
  daemon.Stop();
  EXPECT_TRUE(std::filesystem::is_empty(dir + "/state/collections"));
}

TEST(DaemonHostile, RefusesToStartWithAReadableKeyOrWithoutAKey) {
  const std::string dir = FreshDir("refuse");
  lcm::LCM lcm("memq://");
  DaemonOptions options = InsecureOptions(dir + "/state");
  options.insecure_commands = false;
  EXPECT_THROW(Daemon(options, &lcm), std::invalid_argument);
  options.key_file = WriteKey(dir, 0640);
  EXPECT_THROW(Daemon(options, &lcm), std::runtime_error);
  options.key_file = WriteKey(dir, 0600);
  EXPECT_NO_THROW(Daemon(options, &lcm));
}

TEST(DaemonHostile, InsecureModeIsReportedInStatus) {
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(InsecureOptions(FreshDir("insecure") + "/state"), &lcm);
  daemon.Start();
  auto command = MakeCommand("status", "{}");
  lcm.publish("NANOTUNE_COMMAND", &command);
  const auto answer = listener.WaitAnswer(command.nonce);
  daemon.Stop();
  ASSERT_TRUE(answer);
  EXPECT_TRUE(answer->insecure_commands);
  EXPECT_EQ(answer->answer_state, "done");
}

TEST(DaemonHostile, ASecondDaemonOnTheSameStateDirRefusesToStart) {
  const std::string state = FreshDir("two") + "/state";
  lcm::LCM lcm("memq://");
  Daemon first(InsecureOptions(state), &lcm);
  try {
    Daemon second(InsecureOptions(state), &lcm);
    ADD_FAILURE() << "two daemons share " << state;
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("is locked"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(first.live_model_id().empty());  // the first one is unharmed
}

TEST(DaemonHostile, ACorruptLiveModelIsReportedAndTheLastGoodOneLoaded) {
  const std::string state = FreshDir("corrupt") + "/state";
  lcm::LCM lcm("memq://");
  std::string base_id;
  {
    Daemon daemon(InsecureOptions(state), &lcm);
    base_id = daemon.live_model_id();
  }
  std::string bad_id;
  {
    ModelStore store(state);
    bad_id = store.Add(nn::InitModel(nn::FrontnetSpec(), 9), "ft", base_id);
    store.MakeLive(bad_id);
  }
  std::ofstream(state + "/models/" + bad_id + ".onnx", std::ios::trunc) << "not an onnx file";
  Daemon daemon(InsecureOptions(state), &lcm);
  EXPECT_EQ(daemon.live_model_id(), base_id);
  ASSERT_EQ(daemon.store_problems().size(), 1u);
  EXPECT_NE(daemon.store_problems()[0].find(bad_id), std::string::npos);
}

}  // namespace
}  // namespace nanotune::services
