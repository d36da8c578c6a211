// `nanotune simulate` and `nanotune bench simulate` end to end, through the built
// executable (skipped when it has not been built).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/data/flight_log.h"
#include "core/sim/simulator.h"
#include "test/common/cli_runner.h"

namespace nanotune::sim {
namespace {

namespace fs = std::filesystem;

const fs::path kNanotune = testing_cli::NanotuneBinary();

class SimulateCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(kNanotune)) << kNanotune << " is not built";
    dir_ = fs::temp_directory_path() / ("nanotune_simulate_cli_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Runs `nanotune ARGS` with stdout to `stdout_file`; returns the exit status.
  int Run(const std::string& args, const fs::path& stdout_file) const {
    return testing_cli::RunNanotune(args, stdout_file.string());
  }

  fs::path dir_;
};

TEST_F(SimulateCliTest, WritesTheSimulatedFlightAndRefusesToOverwriteIt) {
  const fs::path log = dir_ / "field.lcmlog";
  const std::string args = "simulate --domain field --subject 2 --duration 5 --rate 4 --seed 9 --out '" + log.string() + "'";
  ASSERT_EQ(Run(args, dir_ / "out.txt"), 0);
  const data::FlightLogReadResult read = data::ReadFlightLog(log.string());
  EXPECT_TRUE(read.issues.empty());

  FlightSpec spec;
  spec.domain = Domain::kField;
  spec.subject = 2;
  spec.duration_s = 5.0;
  spec.rate_hz = 4.0;
  spec.seed = 9;
  const data::Flight expected = SimulateFlight(spec);
  ASSERT_EQ(read.flight.samples.size(), 20u);
  for (size_t i = 0; i < expected.samples.size(); ++i) {
    EXPECT_EQ(read.flight.samples[i].utime, expected.samples[i].utime);
    EXPECT_EQ(cv::countNonZero(read.flight.samples[i].image != expected.samples[i].image), 0);
    EXPECT_EQ(read.flight.samples[i].odometry.Vector(), expected.samples[i].odometry.Vector());
  }

  const auto size = fs::file_size(log);
  EXPECT_NE(Run(args, dir_ / "again.txt"), 0);
  EXPECT_EQ(fs::file_size(log), size);
}

TEST_F(SimulateCliTest, BenchPrintsFramesPerSecond) {
  const fs::path out = dir_ / "bench.json";
  ASSERT_EQ(Run("bench simulate --frames 20", out), 0);
  std::ifstream in(out);
  const nlohmann::json result = nlohmann::json::parse(in);
  EXPECT_GT(result["frames_per_s"].get<double>(), 0.0);
  EXPECT_GT(result["sim_frames_per_s"].get<double>(), 0.0);
  EXPECT_GT(result["field_frames_per_s"].get<double>(), 0.0);
}

}  // namespace
}  // namespace nanotune::sim
