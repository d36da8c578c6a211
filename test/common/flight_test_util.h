#pragma once
// Helpers for the core/data tests: a small synthetic flight with patterned frames
// and known poses, hand-written LCM logs, and a scratch folder per test.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <lcm/lcm-cpp.hpp>

#include "core/data/flight.h"

namespace nanotune::data::testing {

// A fresh, empty folder under the system temp dir, named after the running test;
// removed when the object goes out of scope.
class ScratchDir {
 public:
  ScratchDir();
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  std::string File(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline constexpr int64_t kFirstUtime = 1'000'000;  // 1 s
inline constexpr int64_t kFramePeriodUs = 250'000;  // 4 Hz

// The pixel (row, col) of frame `index`'s pattern.
uint8_t PatternPixel(int index, int row, int col);
cv::Mat PatternImage(int index);

// `count` samples at 4 Hz from kFirstUtime. Sample i: odometry (0.5 i, -0.25 i,
// 1 + 0.1 i, 0.2 i - 1/3 wrapped), drone truth = odometry + (1/7, 0, 0, 0),
// subject truth (3 - 0.1 i, 1/3, 1.7, pi - 0.3 i wrapped); labels computed.
Flight SyntheticFlight(int count);

// Writes a hand-made log event by event (for malformed-log tests).
class RawLogWriter {
 public:
  explicit RawLogWriter(const std::string& path);
  template <typename Message>
  void Write(const std::string& channel, int64_t timestamp, const Message& message) {
    std::vector<uint8_t> bytes(message.getEncodedSize());
    message.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
    WriteBytes(channel, timestamp, bytes);
  }
  void WriteBytes(const std::string& channel, int64_t timestamp, std::vector<uint8_t> bytes);

 private:
  lcm::LogFile log_;
};

// Event offsets of a log, in file order, with their channels and timestamps.
struct EventPlace {
  std::string channel;
  int64_t timestamp;
  int64_t offset;
};
std::vector<EventPlace> EventPlaces(const std::string& path);

// Overwrites `count` bytes of `path` at `offset` with `value`; truncates a file to `size`.
void OverwriteBytes(const std::string& path, int64_t offset, int count, uint8_t value);
void TruncateFile(const std::string& path, int64_t size);

}  // namespace nanotune::data::testing
