#pragma once
// The Crazyflie's state estimate as odometry_t on the host's clock (docs/hardware.md).
// `nanotune bridge crazyflie` reads log packets through Bitcraze's cflib (the Python
// part, services/python/nanotune_crazyflie/link.py) and hands each one here: the 24-bit
// millisecond tick since boot is mapped onto host utime, the firmware's units become
// those of docs/flight_logs.md (yaw in degrees -> rad in (-pi, pi]), and a sample that
// is repeated, stale, not finite or out of range is refused and counted.

#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <string>

#include "nanotune_msgs/odometry_t.hpp"

namespace nanotune::services {

// Maps a drone clock (us since boot) onto host utime. Each packet's receive time minus
// its tick is the clock offset plus that packet's latency, so the least-delayed packets
// bound the offset from above: the lower envelope. The envelope is kept as the minimum
// of each bucket (1 s) over a sliding window (20 s), and a line through those minima
// gives offset and drift (the two crystals differ by tens of ppm). Reset() starts a new
// stream (after a reboot the tick starts again from 0).
class TickClock {
 public:
  struct Options {
    int64_t bucket_us = 1'000'000;
    int64_t window_us = 20'000'000;
  };
  TickClock() : TickClock(Options{}) {}
  explicit TickClock(Options options);

  // Host utime of the drone time `tick_us`, received at host time `receive_us`.
  // Ticks must not go back within a stream (asserted).
  int64_t Map(int64_t tick_us, int64_t receive_us);
  void Reset();

  // The estimate Map uses: host utime minus drone time at `tick_us`, and its slope (ppm).
  double OffsetUs(int64_t tick_us) const;
  double DriftPpm() const { return slope_ * 1e6; }

 private:
  struct Bucket {
    int64_t start_tick_us;
    int64_t tick_us;        // of the least-delayed packet
    int64_t min_offset_us;  // its receive time minus its tick
  };
  void Fit();

  Options options_;
  std::deque<Bucket> buckets_;
  double intercept_ = 0.0;  // offset at reference_tick_us_
  double slope_ = 0.0;
  int64_t reference_tick_us_ = 0;
};

// One log packet as the link reads it: tick and the firmware's units.
struct CrazyflieSample {
  int64_t tick_ms = 0;      // 24-bit, wraps after 4.66 h
  int64_t receive_us = 0;   // host time when cflib delivered it
  double x = 0, y = 0, z = 0;  // m
  double yaw_deg = 0;          // degrees, as stateEstimate.yaw
  double vx = 0, vy = 0, vz = 0;  // m/s
};

// Parses the link's "S tick receive_us x y z yaw_deg vx vy vz" line; nullopt when it is
// not one (throws nothing: a garbled line is counted by the caller).
std::optional<CrazyflieSample> ParseSampleLine(const std::string& line);

class CrazyflieOdometry {
 public:
  struct Options {
    int64_t period_ms = 10;               // the log block's period, for counting drops
    double max_abs_position_m = 1000.0;   // |x|, |y|, |z| beyond this are refused
    double max_abs_speed_mps = 50.0;      // |vx|, |vy|, |vz| beyond this are refused
    double max_abs_yaw_deg = 360.0;       // the firmware logs (-180, 180]
    int64_t reboot_step_back_ms = 1000;   // a tick this far back is a reboot, not a stale packet
    TickClock::Options clock;
  };
  CrazyflieOdometry() : CrazyflieOdometry(Options{}) {}
  explicit CrazyflieOdometry(Options options);

  // The odometry of `sample`, or nullopt when it is refused (see counters()).
  std::optional<nanotune_msgs::odometry_t> Convert(const CrazyflieSample& sample);

  // published, dropped (ticks missing within a stream), reboots, repeated, stale,
  // refused_non_finite, refused_out_of_range, clock_clamped (a utime lifted to stay
  // increasing while the clock estimate settles).
  const std::map<std::string, int64_t>& counters() const { return counters_; }

 private:
  std::optional<std::string> RefusalOf(const CrazyflieSample& sample) const;
  // The unwrapped tick (ms) of a 24-bit tick, or nullopt when it is repeated or stale;
  // a reboot resets the stream.
  std::optional<int64_t> Unwrap(int64_t tick_ms);

  Options options_;
  TickClock clock_;
  std::map<std::string, int64_t> counters_;
  bool in_stream_ = false;
  int64_t wraps_ = 0;
  int64_t last_tick_ms_ = 0;  // unwrapped
  int64_t last_utime_ = 0;    // across streams: utimes never go back
  bool have_last_pose_ = false;
  double last_yaw_rad_ = 0.0;
  int64_t last_pose_utime_ = 0;
};

// Degrees to radians in (-pi, pi].
double YawDegreesToRadians(double degrees);

}  // namespace nanotune::services
