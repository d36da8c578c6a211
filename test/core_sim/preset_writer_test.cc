// WritePresetFile streams a preset's segments into one flight log: read back, it holds
// every segment's frames, bit for bit what SimulateFlight renders for that segment.
#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/data/flight_log.h"
#include "core/sim/simulator.h"

namespace nanotune::sim {
namespace {

TEST(PresetWriter, StreamsEverySegmentIntoOneLog) {
  PresetFile file;
  file.file_name = "two.lcmlog";
  for (uint64_t seed : {5u, 6u}) {
    FlightSpec spec;
    spec.duration_s = 2.0;
    spec.rate_hz = 4.0;
    spec.seed = seed;
    file.segments.push_back(spec);
  }
  file.segments[1].start_utime = file.segments[0].start_utime + 100'000'000;
  const std::string path =
      (std::filesystem::path(::testing::TempDir()) / ("preset_" + std::to_string(getpid()) + ".lcmlog")).string();
  std::filesystem::remove(path);
  size_t last_done = 0, last_total = 0;
  const data::Flight summary = WritePresetFile(file, path, {}, [&](size_t done, size_t total) {
    last_done = done;
    last_total = total;
  });
  EXPECT_EQ(last_total, 16u);  // 2 segments x 2 s x 4 Hz
  EXPECT_EQ(last_done, 16u);
  ASSERT_EQ(summary.samples.size(), 16u);
  EXPECT_TRUE(summary.samples[0].image.empty());  // the summary keeps no frames

  const data::FlightLogReadResult read = data::ReadFlightLog(path);
  EXPECT_TRUE(read.issues.empty());
  ASSERT_EQ(read.flight.samples.size(), 16u);
  size_t k = 0;
  for (const FlightSpec& spec : file.segments) {
    const data::Flight alone = SimulateFlight(spec);
    for (const data::Sample& sample : alone.samples) {
      EXPECT_EQ(read.flight.samples[k].utime, sample.utime);
      EXPECT_EQ(cv::norm(read.flight.samples[k].image, sample.image, cv::NORM_INF), 0.0);
      ++k;
    }
  }
  EXPECT_THROW(WritePresetFile(file, path), std::runtime_error);  // never overwrites
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace nanotune::sim
