// A collection survives the daemon being killed in the middle of it: every sample
// offered before the kill is in the log the next start recovers.
#include "services/collector.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/data/flight_log.h"
#include "services/daemon.h"
#include "services/model_store.h"
#include "test/common/flight_test_util.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

namespace fs = std::filesystem;
using data::testing::PatternImage;
using data::testing::ScratchDir;
using data::testing::SyntheticFlight;

constexpr int kOffered = 9;

// Offers the first `count` samples of the synthetic flight to a collector writing
// `path` (every frame, no end), then dies by SIGKILL as a crashed daemon would: no
// destructor runs, nothing is closed.
void CollectThenGetKilled(const std::string& path, int count) {
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    CollectOptions options;
    options.rate_hz = 0;
    options.duration_s = 1e6;
    Collector collector(path, options);
    const data::Flight flight = SyntheticFlight(count);
    for (const data::Sample& sample : flight.samples) collector.Offer(sample);
    kill(getpid(), SIGKILL);
    _exit(1);  // not reached
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "status " << status;
}

TEST(CollectorTest, AKilledCollectionIsRecoveredWithEverySampleOffered) {
  ScratchDir dir;
  const std::string path = dir.File("c1.lcmlog");
  CollectThenGetKilled(path, kOffered);
  ASSERT_FALSE(fs::exists(path));  // not closed, so not published

  EXPECT_EQ(RecoverPartialCollections(dir.path().string()), std::vector<std::string>{path});
  const data::FlightLogReadResult read = data::ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.samples.size(), static_cast<size_t>(kOffered));
  const data::Flight offered = SyntheticFlight(kOffered);
  for (int i = 0; i < kOffered; ++i) {
    EXPECT_EQ(read.flight.samples[i].utime, offered.samples[i].utime);
    EXPECT_EQ(cv::norm(read.flight.samples[i].image, PatternImage(i), cv::NORM_INF), 0.0) << "frame " << i;
  }
  // Nothing is left to recover a second time, and nothing else is in the folder.
  EXPECT_TRUE(RecoverPartialCollections(dir.path().string()).empty());
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
}

TEST(CollectorTest, APartialLogIsLeftInPlaceWhenItsNameWasTakenMeanwhile) {
  ScratchDir dir;
  const std::string path = dir.File("c1.lcmlog");
  CollectThenGetKilled(path, 3);
  data::WriteFlightLog(SyntheticFlight(1), path);  // someone else's log under that name

  EXPECT_TRUE(RecoverPartialCollections(dir.path().string()).empty());
  EXPECT_EQ(data::ReadFlightLog(path).flight.samples.size(), 1u);  // theirs, untouched
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 2);  // ours kept
}

TEST(CollectorTest, AnUnreadablePartialLogIsLeftInPlaceAndTheRestRecovered) {
  ScratchDir dir;
  CollectThenGetKilled(dir.File("c1.lcmlog"), 3);
  const std::string garbage = dir.File(".c2.lcmlog.tmp-AbC123");  // named as AtomicFile names its files
  std::ofstream(garbage) << "not an LCM log";
  EXPECT_EQ(RecoverPartialCollections(dir.path().string()), std::vector<std::string>{dir.File("c1.lcmlog")});
  EXPECT_TRUE(fs::exists(garbage));  // kept for a person to look at, never deleted
  EXPECT_FALSE(fs::exists(dir.File("c2.lcmlog")));
}

TEST(CollectorTest, TheNextDaemonStartRecoversAndJournalsAKilledCollection) {
  const std::string state = testing::FreshDir("recover") + "/state";
  fs::create_directories(state + "/collections");
  const std::string path = state + "/collections/c1.lcmlog";
  CollectThenGetKilled(path, kOffered);
  {
    lcm::LCM lcm("memq://");
    Daemon daemon(testing::InsecureOptions(state), &lcm);
  }
  EXPECT_EQ(ModelStore(state).Collections(), std::vector<std::string>{path});
  EXPECT_EQ(data::ReadFlightLog(path).flight.samples.size(), static_cast<size_t>(kOffered));
}

TEST(CollectorTest, AFinishedCollectionIsPublishedAndLeavesNoPartialFile) {
  ScratchDir dir;
  const std::string path = dir.File("c1.lcmlog");
  CollectOptions options;
  options.rate_hz = 0;
  options.size = 4;
  Collector collector(path, options);
  bool ended = false;
  for (const data::Sample& sample : SyntheticFlight(6).samples) ended = collector.Offer(sample) || ended;
  EXPECT_TRUE(ended);
  EXPECT_TRUE(collector.finished());
  EXPECT_EQ(data::ReadFlightLog(path).flight.samples.size(), 4u);
  EXPECT_TRUE(RecoverPartialCollections(dir.path().string()).empty());
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
}

// A stream slower than the rate asked is collected at the rate it has, and the answer
// says so: SyntheticFlight's frames come at 4 Hz.
TEST(CollectorTest, AStreamSlowerThanTheRateAskedIsNamed) {
  for (const double rate_hz : {8.0, 4.0, 2.0}) {
    SCOPED_TRACE(rate_hz);
    ScratchDir dir;
    CollectOptions options;
    options.rate_hz = rate_hz;
    options.duration_s = 1e6;
    Collector collector(dir.File("c.lcmlog"), options);
    for (const data::Sample& sample : SyntheticFlight(17).samples) collector.Offer(sample);
    const double expected_hz = std::min(rate_hz, 4.0);
    EXPECT_EQ(collector.frames(), rate_hz >= 4.0 ? 17 : 9);
    EXPECT_NEAR(collector.achieved_rate_hz(), expected_hz, 1e-9);
    if (rate_hz > 4.0) {
      EXPECT_EQ(collector.rate_note(), "the frames came at 4.0 Hz, below the 8 Hz asked: the stream is slower");
    } else {
      EXPECT_EQ(collector.rate_note(), "");
    }
  }
}

// `collect {"hold": ...}`: the operator's statement is logged at the frame where the
// hold begins (start_s after the first frame), with the pose as stated (default:
// facing the drone 1.5 m ahead), so that `finetune` finds it in the collection.
TEST(CollectorTest, AHoldArgumentIsLoggedAsTheOperatorsStatement) {
  ScratchDir dir;
  const std::string path = dir.File("held.lcmlog");
  CollectOptions options = ParseCollectOptions(R"({"rate_hz": 0, "duration_s": 10, "hold": {"start_s": 0.5, "duration_s": 1, "phi": 0.25}})");
  ASSERT_EQ(options.holds.size(), 1u);
  Collector collector(path, options);
  const data::Flight flight = SyntheticFlight(8);  // 4 Hz
  for (const data::Sample& sample : flight.samples) collector.Offer(sample);
  collector.Finish();
  const data::FlightLogReadResult read = data::ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.holds.size(), 1u);
  const data::SubjectHold& hold = read.flight.holds[0];
  EXPECT_EQ(hold.utime_begin, flight.samples[0].utime + 500'000);
  EXPECT_EQ(hold.utime_end, flight.samples[0].utime + 1'500'000);
  EXPECT_EQ(hold.pose.Vector(), (geometry::Pose4d{1.5, 0.0, 0.0, 0.25}.Vector()));
  // The hold event sits right before the frame it begins at (frame 2, 0.5 s in).
  std::vector<std::string> channels;
  for (const auto& place : data::testing::EventPlaces(path)) channels.push_back(place.channel);
  const data::FlightChannels names;
  const auto at = std::find(channels.begin(), channels.end(), names.hold);
  ASSERT_NE(at, channels.end());
  EXPECT_EQ(std::count(channels.begin(), at, names.camera), 2);
}

TEST(CollectorTest, BadHoldArgumentsAreRefusedNamingThem) {
  const auto message = [](const std::string& args) {
    try {
      ParseCollectOptions(args);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message(R"({"hold": {"x": 1.5}})").find("needs duration_s"), std::string::npos);
  EXPECT_NE(message(R"({"duration_s": 20, "hold": {"duration_s": 30}})").find("inside the collection's 20"),
            std::string::npos);
  EXPECT_NE(message(R"({"hold": {"duration_s": 5, "x": "far"}})").find("hold.x must be a number"), std::string::npos);
  EXPECT_NE(message(R"({"hold": {"duration_s": 5, "x": 50}})").find("from the drone"), std::string::npos);
  EXPECT_NE(message(R"({"hold": {"duration_s": 5, "yaw": 1}})").find("unknown hold argument \"yaw\""),
            std::string::npos);
  EXPECT_NE(message(R"({"hold": 5})").find("hold must be an object"), std::string::npos);
  EXPECT_EQ(message(R"({"hold": {"duration_s": 5}})"), "accepted");
  EXPECT_EQ(message(R"({"hold": [{"duration_s": 5}, {"start_s": 6, "duration_s": 5, "phi": 1.5}]})"), "accepted");
  EXPECT_NE(message(R"({"hold": [{"duration_s": 5}, {"start_s": 4, "duration_s": 5}]})").find("must start after"),
            std::string::npos);
}

TEST(CollectorTest, ACollectionEndsCompleteWhenTheDiskRunsLow) {
  ScratchDir dir;
  const std::string path = dir.File("c1.lcmlog");
  CollectOptions options;
  options.rate_hz = 0;
  options.duration_s = 1e6;
  // More free space than any disk has: the first sync finds the disk "full".
  options.min_free_mb = 1e12;
  Collector collector(path, options);
  const data::Flight flight = SyntheticFlight(6);
  EXPECT_TRUE(collector.Offer(flight.samples[0]));
  EXPECT_TRUE(collector.finished());
  EXPECT_NE(collector.stop_reason().find("below"), std::string::npos) << collector.stop_reason();
  EXPECT_FALSE(collector.Offer(flight.samples[1]));
  EXPECT_EQ(data::ReadFlightLog(path).flight.samples.size(), 1u);  // what it had, complete
  EXPECT_GT(FreeDiskMb(dir.path().string()), 0.0);
}

}  // namespace
}  // namespace nanotune::services
