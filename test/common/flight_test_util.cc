#include "test/common/flight_test_util.h"

#include <gtest/gtest.h>

#include <fstream>
#include <numbers>
#include <stdexcept>

#include "core/data/flight_log.h"

namespace nanotune::data::testing {

namespace fs = std::filesystem;

ScratchDir::ScratchDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string name = info != nullptr
                               ? std::string(info->test_suite_name()) + "." + info->name()
                               : std::string("no_test");
  path_ = fs::temp_directory_path() / ("nanotune_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

ScratchDir::~ScratchDir() {
  std::error_code ignored;
  fs::remove_all(path_, ignored);
}

uint8_t PatternPixel(int index, int row, int col) {
  return static_cast<uint8_t>((row * 7 + col * 3 + index * 11) & 0xFF);
}

cv::Mat PatternImage(int index) {
  cv::Mat image(kFrameHeight, kFrameWidth, CV_8UC1);
  for (int row = 0; row < kFrameHeight; ++row) {
    for (int col = 0; col < kFrameWidth; ++col) image.at<uint8_t>(row, col) = PatternPixel(index, row, col);
  }
  return image;
}

Flight SyntheticFlight(int count) {
  Flight flight;
  flight.name = "synthetic";
  for (int i = 0; i < count; ++i) {
    Sample sample;
    sample.utime = kFirstUtime + i * kFramePeriodUs;
    sample.image = PatternImage(i);
    sample.odometry = {0.5 * i, -0.25 * i, 1.0 + 0.1 * i, geometry::WrapAngle(0.2 * i - 1.0 / 3.0)};
    sample.drone_truth = geometry::Pose4d{sample.odometry.x + 1.0 / 7.0, sample.odometry.y,
                                          sample.odometry.z, sample.odometry.phi};
    sample.subject_truth = geometry::Pose4d{3.0 - 0.1 * i, 1.0 / 3.0, 1.7,
                                            i == 0 ? std::numbers::pi
                                                   : geometry::WrapAngle(std::numbers::pi - 0.3 * i)};
    sample.label = sample.drone_truth->Between(*sample.subject_truth);
    flight.samples.push_back(std::move(sample));
  }
  return flight;
}

RawLogWriter::RawLogWriter(const std::string& path) : log_(path, "w") {
  if (!log_.good()) throw std::runtime_error("cannot create " + path);
}

void RawLogWriter::WriteBytes(const std::string& channel, int64_t timestamp,
                              std::vector<uint8_t> bytes) {
  lcm::LogEvent event;
  event.eventnum = 0;
  event.timestamp = timestamp;
  event.channel = channel;
  event.datalen = static_cast<int32_t>(bytes.size());
  event.data = bytes.data();
  if (log_.writeEvent(&event) != 0) throw std::runtime_error("writing an event failed");
}

std::vector<EventPlace> EventPlaces(const std::string& path) {
  std::vector<EventPlace> places;
  std::vector<LogIssue> issues;
  ForEachLogEvent(
      path,
      [&](const LogEventView& event) {
        places.push_back({std::string(event.channel), event.timestamp, event.file_offset});
      },
      issues);
  if (!issues.empty()) throw std::runtime_error("EventPlaces: " + path + " is damaged");
  return places;
}

void OverwriteBytes(const std::string& path, int64_t offset, int count, uint8_t value) {
  std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
  file.seekp(offset);
  for (int i = 0; i < count; ++i) file.put(static_cast<char>(value));
  if (!file) throw std::runtime_error("OverwriteBytes failed on " + path);
}

void TruncateFile(const std::string& path, int64_t size) { fs::resize_file(path, size); }

}  // namespace nanotune::data::testing
