// libFuzzer entry point: the daemon's intake path after decoding, on arbitrary streams
// of message times (services/message_intake.h, sample_assembler.h, health_monitor.h).
// Each 11-byte record is a channel (camera, odometry, drone or subject mocap), a utime
// (any int64, INT64_MIN and INT64_MAX included) and an arrival step in ms; as in the
// daemon, a message passes the utime validation and its channel's time-order guard
// before the sample assembler and the health monitor see it. Built with UBSan, it
// checks that no signed arithmetic on hostile times overflows.
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "services/health_monitor.h"
#include "services/message_intake.h"
#include "services/sample_assembler.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace nanotune;
  using namespace nanotune::services;
  HealthOptions health_options;
  health_options.max_frames = 64;
  HealthMonitor health(health_options);
  SampleAssembler assembler([&](const data::Sample& sample) { health.AddSample(sample); }, [](int64_t) {});
  TimeOrderGuard guards[4];
  TimeOrderGuard unvalidated;  // the guard alone must take any int64
  auto arrival = TimeOrderGuard::Clock::time_point{};
  for (size_t at = 0; at + 11 <= size; at += 11) {
    const int channel = data[at] % 4;
    uint64_t bits = 0;
    for (int k = 0; k < 8; ++k) bits = (bits << 8) | data[at + 1 + k];
    int64_t utime;
    std::memcpy(&utime, &bits, sizeof utime);
    arrival += std::chrono::milliseconds((data[at + 9] << 8) | data[at + 10]);
    (void)unvalidated.Check(utime, arrival);
    std::string detail;
    nanotune_msgs::odometry_t odometry{};
    odometry.utime = utime;
    if (ValidateOdometry(odometry, &detail)) continue;  // the same utime bounds for every channel
    if (!TimeOrderGuard::Accepted(guards[channel].Check(utime, arrival))) continue;
    const geometry::Pose4d pose{0.1 * channel, 0.0, 1.0, 0.0};
    switch (channel) {
      case 0:
        assembler.AddFrame(utime, cv::Mat());
        health.AddPrediction(utime, pose);
        break;
      case 1: assembler.AddOdometry(utime, pose); break;
      case 2: assembler.AddDroneMocap(utime, pose); break;
      default: assembler.AddSubjectMocap(utime, pose); break;
    }
  }
  assembler.Flush();
  (void)health.Reading();
  return 0;
}
