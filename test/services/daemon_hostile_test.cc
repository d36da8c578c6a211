// Hostile input to the in-process daemon: every bad message is counted by cause and
// never becomes a pose; forged, stale, replayed and unsigned commands are rejected;
// the daemon refuses to start with a key others can read, or without a key.
#include <sys/stat.h>

#include <cmath>
#include <fstream>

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
  DaemonOptions options = InsecureOptions(dir + "/state");
  options.insecure_commands = false;
  options.key_file = WriteKey(dir, 0600);
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(options, &lcm);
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
  const auto good_answers = listener.Answers(good.nonce);  // the command's, then its replay's
  ASSERT_EQ(good_answers.size(), 2u);
  EXPECT_EQ(good_answers[0].answer_state, "done");
  EXPECT_EQ(good_answers[1].answer_message, "replayed_command");
  EXPECT_EQ(listener.Answers(forged.nonce).back().answer_message, "bad_tag");
  EXPECT_EQ(listener.Answers(stale.nonce).back().answer_message, "stale_command");
  EXPECT_EQ(listener.Answers(tampered.nonce).back().answer_state, "rejected");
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
