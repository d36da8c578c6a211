// `nanotune flight info|frames` end to end, through the built executable (skipped
// when it has not been built).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "test/common/cli_runner.h"
#include "test/common/flight_test_util.h"

namespace nanotune::data {
namespace {

namespace fs = std::filesystem;

using testing_cli::RunNanotune;
const fs::path kNanotune = testing_cli::NanotuneBinary();

class FlightCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(kNanotune)) << kNanotune << " is not built";
    log_ = dir_.File("cli.lcmlog");
    WriteFlightLog(testing::SyntheticFlight(5), log_);
  }
  testing::ScratchDir dir_;
  std::string log_;
};

TEST_F(FlightCliTest, InfoJsonHasFramesDurationAndChannels) {
  const std::string out = dir_.File("info.json");
  ASSERT_EQ(RunNanotune("flight info '" + log_ + "' --json", out), 0);
  std::ifstream in(out);
  const nlohmann::json info = nlohmann::json::parse(in);
  EXPECT_EQ(info["frames"], 5);
  EXPECT_DOUBLE_EQ(info["duration_s"].get<double>(), 1.0);  // 4 periods of 0.25 s
  ASSERT_EQ(info["channels"].size(), 4u);
  EXPECT_EQ(info["channels"]["NANOTUNE_CAMERA"]["events"], 5);
  EXPECT_DOUBLE_EQ(info["channels"]["NANOTUNE_CAMERA"]["rate_hz"].get<double>(), 4.0);
  EXPECT_TRUE(info["issues"].empty());
}

TEST_F(FlightCliTest, FramesWritesOnePngPerFrameAndRefusesToOverwrite) {
  const fs::path frames = dir_.path() / "frames";
  const std::string out = dir_.File("frames.txt");
  const std::string args = "flight frames '" + log_ + "' --out '" + frames.string() + "'";
  ASSERT_EQ(RunNanotune(args, out), 0);
  EXPECT_EQ(std::distance(fs::directory_iterator(frames), fs::directory_iterator()), 5);
  EXPECT_TRUE(fs::exists(frames / "000001000000.png"));
  EXPECT_TRUE(fs::exists(frames / "000002000000.png"));
  EXPECT_NE(RunNanotune(args, out), 0);
  EXPECT_EQ(RunNanotune(args + " --force", out), 0);
}

TEST_F(FlightCliTest, InfoOnAFileThatIsNotALogFails) {
  const std::string text = dir_.File("notes.txt");
  { std::ofstream(text) << "hello\n"; }
  EXPECT_NE(RunNanotune("flight info '" + text + "'", dir_.File("out.txt")), 0);
}

}  // namespace
}  // namespace nanotune::data
