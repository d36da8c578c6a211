// The domain-shift alarm through the daemon: the shipped model (trained in `sim`)
// keeps its predictions consistent with the odometry on a sim flight, not on a field
// flight, which raises the alarm; a collection and a checked fine-tune on that field
// flight go live, and on another flight of the subject in the same room, which no
// model trained on, the new model is not worse than the old one.
// (Residuals of the shipped model on 40 s flights, seeds 21-25, measured while
// choosing the threshold: sim 0.09-0.18, field 0.13-0.35. The flights below: sim
// seed 21 0.156; field subject 1 seed 21, 120 s, 0.233 in the daemon's window.)
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/sim/random.h"
#include "core/train/method_choice.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

using namespace services::testing;

constexpr double kThreshold = 0.2;
// The share of MAE by which an offered model may be worse on a held-out flight.
constexpr double kWorseMaeShare = 0.02;

// MAE (mean over x, y, z, phi) of the poses published from `first` on against the
// labels of the flight they were computed from.
double PosesMae(const std::vector<nanotune_msgs::pose_estimate_t>& poses, size_t first, const data::Flight& flight) {
  std::map<int64_t, geometry::Pose4d> label_at;
  for (const data::Sample& s : flight.samples) label_at[s.utime] = *s.label;
  double sum = 0.0;
  int n = 0;
  for (size_t k = first; k < poses.size(); ++k) {
    const auto it = label_at.find(poses[k].utime);
    if (it == label_at.end()) continue;
    const geometry::Pose4d p{poses[k].x, poses[k].y, poses[k].z, poses[k].phi};
    sum += geometry::PoseDifference(p, it->second).cwiseAbs().mean();
    ++n;
  }
  EXPECT_GT(n, 100);
  return n > 0 ? sum / n : 0.0;
}

TEST(DaemonHealth, FieldFlightRaisesTheAlarmAndACheckedFineTuneIsNoWorseElsewhere) {
  const int64_t t0 = 1'700'000'000'000'000;
  const data::Flight sim_flight = ShortFlight(sim::Domain::kSim, 40, 21, t0);
  // The room of the seed-21 flight (its residual was measured when the threshold was chosen).
  const uint64_t kRoom = sim::DeriveSeed(21, "room");
  const data::Flight field = ShortFlight(sim::Domain::kField, 120, 21, t0 + 100'000'000, 1, kRoom);
  // Another flight of the subject in the same room, later: what the drone sees after
  // the fine-tune, none of it trained on.
  const data::Flight field_later = ShortFlight(sim::Domain::kField, 60, 22, t0 + 300'000'000, 1, kRoom);

  DaemonOptions options = InsecureOptions(FreshDir("health") + "/state");
  options.health = {.dt_s = 1.0, .window_pairs = 40, .min_pairs = 10, .threshold = kThreshold};
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  Daemon daemon(options, &lcm);
  daemon.Start();
  const std::string base_id = daemon.live_model_id();

  Replay(lcm, listener, sim_flight);
  HealthReading health = daemon.health();
  EXPECT_GE(health.pairs, 10);
  EXPECT_LT(health.residual, kThreshold);
  EXPECT_FALSE(health.alarm);
  EXPECT_FALSE(health.subject_assumed_still);

  // Collect the field flight while it plays (every frame but the last, which the
  // assembler completes only when a later frame arrives).
  auto collect = MakeCommand("collect", nlohmann::json({{"duration_s", 200}, {"rate_hz", 0},
                                                        {"size", field.samples.size() - 1}}).dump());
  lcm.publish("NANOTUNE_COMMAND", &collect);
  Replay(lcm, listener, field);
  health = daemon.health();
  std::printf("health residual on the field flight: %.3f\n", health.residual);
  EXPECT_GT(health.residual, kThreshold);
  EXPECT_TRUE(health.alarm);
  const auto collected = listener.WaitAnswer(collect.nonce);
  ASSERT_TRUE(collected);
  ASSERT_EQ(collected->answer_state, "done") << collected->answer_message;
  const std::string log = nlohmann::json::parse(collected->payload_json)["file"];
  // The collection is an ordinary flight log: every frame with its odometry and labels.
  const data::FlightLogReadResult read = data::ReadFlightLog(log);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.samples.size(), field.samples.size() - 1);
  for (size_t k = 0; k < read.flight.samples.size(); ++k) {
    EXPECT_EQ(read.flight.samples[k].utime, field.samples[k].utime);
    EXPECT_EQ(cv::norm(read.flight.samples[k].image, field.samples[k].image, cv::NORM_INF), 0.0);
    EXPECT_EQ(read.flight.samples[k].odometry.x, field.samples[k].odometry.x);
    ASSERT_TRUE(read.flight.samples[k].label);
  }

  // Ideal labels (the collection has motion capture): 40 s of self-supervision gain
  // nothing the check can see (it refused t32+sc here: MAE 0.397 against 0.392), and
  // what this test is about is the alarm, not the labels.
  auto finetune = MakeCommand("finetune", R"({"labels": "ideal", "swap": true})");
  lcm.publish("NANOTUNE_COMMAND", &finetune);
  const auto tuned = listener.WaitAnswer(finetune.nonce, 600);
  ASSERT_TRUE(tuned);
  std::printf("finetune: %s\n", tuned->answer_message.c_str());
  ASSERT_EQ(tuned->answer_state, "done") << tuned->answer_message;
  // method auto (the default): the answer names the chosen candidate and every one tried,
  // each trained method with each of its blends with the live model.
  const nlohmann::json payload = nlohmann::json::parse(tuned->payload_json);
  ASSERT_EQ(payload.at("methods").size(), train::kAutoMethods.size() * train::kAutoBlends.size()) << payload.dump();
  EXPECT_TRUE(std::ranges::find(train::kAutoBlends, payload.at("blend").get<double>()) != train::kAutoBlends.end())
      << payload.dump();
  for (const nlohmann::json& trial : payload.at("methods")) EXPECT_TRUE(trial.contains("blend")) << trial.dump();
  const std::string new_id = daemon.live_model_id();
  EXPECT_NE(new_id, base_id);

  const size_t before_tuned = listener.poses().size();
  Replay(lcm, listener, field_later);
  const HealthReading tuned_health = daemon.health();
  EXPECT_GE(tuned_health.pairs, 10);
  EXPECT_EQ(listener.poses().back().model_id, new_id);
  const double tuned_mae = PosesMae(listener.poses(), before_tuned, field_later);

  auto rollback = MakeCommand("rollback", "{}");
  lcm.publish("NANOTUNE_COMMAND", &rollback);
  const auto rolled = listener.WaitAnswer(rollback.nonce);
  ASSERT_TRUE(rolled);
  EXPECT_EQ(rolled->answer_state, "done");
  EXPECT_EQ(daemon.live_model_id(), base_id);
  // The same held-out flight again (later clock) under the base model.
  data::Flight field_again = field_later;
  for (data::Sample& s : field_again.samples) s.utime += 200'000'000;
  const size_t before_base = listener.poses().size();
  Replay(lcm, listener, field_again);
  const HealthReading base_health = daemon.health();
  const double base_mae = PosesMae(listener.poses(), before_base, field_again);
  std::printf("held-out flight: MAE %.3f fine-tuned, %.3f base; health residual %.3f fine-tuned, %.3f base\n",
              tuned_mae, base_mae, tuned_health.residual, base_health.residual);
  // What the check offered is not worse on a flight it never saw (the issue's bound:
  // +2% MAE). Measured: 0.355 against 0.361. With a 40 s collection instead, the
  // check passed a candidate (held-back MAE 0.392 -> 0.218) that was worse on this
  // flight (0.408 against 0.295): the held-back quarter sits right after the frames
  // trained on. The health residual, which assumes a still subject, says little of
  // either: 0.348 fine-tuned against 0.280 base here.
  EXPECT_LE(tuned_mae, base_mae * (1.0 + kWorseMaeShare));
  daemon.Stop();
}

TEST(DaemonHealth, TheAlarmStartsACollectionWhenAsked) {
  const data::Flight field = ShortFlight(sim::Domain::kField, 30, 21, 1'700'000'100'000'000, 1);
  const std::string state = FreshDir("auto") + "/state";
  DaemonOptions options = InsecureOptions(state);
  options.health = {.dt_s = 1.0, .window_pairs = 40, .min_pairs = 10, .threshold = kThreshold};
  options.status_period_s = 0.1;
  options.auto_collect = true;
  options.auto_collect_options.duration_s = 3.0;
  options.auto_collect_options.rate_hz = 0.0;  // every frame
  lcm::LCM lcm("memq://");
  Listener listener(lcm);
  {
    Daemon daemon(options, &lcm);
    daemon.Start();
    for (size_t k = 0; k < field.samples.size(); ++k) {
      PublishSample(lcm, field.samples[k], static_cast<int64_t>(k));
      ASSERT_TRUE(listener.WaitPoses(k + 1));
      // Let the status thread see the alarm before the flight is over (not a timing
      // assertion: it only paces the replay once the alarm is up).
      if (daemon.health().alarm) std::this_thread::sleep_for(std::chrono::milliseconds(30));
    }
    daemon.Stop();
    EXPECT_TRUE(daemon.health().alarm);
  }  // the daemon holds its state dir until it is gone
  const std::vector<std::string> collections = ModelStore(state).Collections();
  ASSERT_EQ(collections.size(), 1u);
  const data::Flight collected = data::ReadFlightLog(collections[0]).flight;
  EXPECT_GE(collected.samples.size(), 4u);
  EXPECT_LE(collected.duration_s(), 3.0);
}

TEST(DaemonHealth, AFloodOfFramesMicrosecondsApartIsBoundedByCount) {
  HealthMonitor monitor(HealthOptions{});
  data::Sample sample;
  sample.odometry = geometry::Pose4d{};
  for (int64_t k = 0; k < 20'000; ++k) {
    sample.utime = 1'000'000'000 + k;  // all inside the 3 s span the window keeps
    monitor.AddSample(sample);
    monitor.AddPrediction(sample.utime, geometry::Pose4d{});
  }
  EXPECT_EQ(monitor.remembered_frames(), HealthOptions{}.max_frames);
}

}  // namespace
}  // namespace nanotune::services
