#include "services/crazyflie_odometry.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <numbers>
#include <sstream>

#include "core/geometry/pose4.h"

namespace nanotune::services {
namespace {

constexpr int64_t kTickWrapMs = int64_t{1} << 24;  // the log packet's 24-bit tick
constexpr int64_t kWrapToleranceMs = 60'000;       // a wrap lands within a minute of 2^24
constexpr int kMinBucketsForDrift = 5;             // fewer: a line through them is mostly noise
constexpr double kMaxDrift = 500e-6;               // crystals are tens of ppm apart

}  // namespace

TickClock::TickClock(Options options) : options_(options) {
  assert(options_.bucket_us > 0 && options_.window_us >= options_.bucket_us);
}

void TickClock::Reset() {
  buckets_.clear();
  intercept_ = slope_ = 0.0;
  reference_tick_us_ = 0;
}

int64_t TickClock::Map(int64_t tick_us, int64_t receive_us) {
  assert(buckets_.empty() || tick_us >= buckets_.back().tick_us);
  const int64_t offset = receive_us - tick_us;
  if (buckets_.empty() || tick_us - buckets_.back().start_tick_us >= options_.bucket_us) {
    buckets_.push_back({tick_us, tick_us, offset});
    while (tick_us - buckets_.front().start_tick_us > options_.window_us) buckets_.pop_front();
    Fit();
  } else if (offset < buckets_.back().min_offset_us) {
    buckets_.back().tick_us = tick_us;
    buckets_.back().min_offset_us = offset;
    if (buckets_.size() == 1) Fit();
  }
  return tick_us + static_cast<int64_t>(std::llround(OffsetUs(tick_us)));
}

double TickClock::OffsetUs(int64_t tick_us) const {
  if (buckets_.empty()) return 0.0;
  const double fitted = intercept_ + slope_ * static_cast<double>(tick_us - reference_tick_us_);
  // Every packet's offset bounds the true one from above: a fit above the bucket being
  // filled is late, so the bucket's minimum wins.
  return std::min(fitted, static_cast<double>(buckets_.back().min_offset_us));
}

void TickClock::Fit() {
  // The buckets that are complete (all but the newest) carry the envelope; until there is
  // one, the newest one alone.
  const size_t complete = buckets_.size() > 1 ? buckets_.size() - 1 : 1;
  reference_tick_us_ = buckets_[complete - 1].tick_us;
  if (complete < kMinBucketsForDrift) {
    int64_t lowest = buckets_[0].min_offset_us;
    for (size_t i = 0; i < complete; ++i) lowest = std::min(lowest, buckets_[i].min_offset_us);
    intercept_ = static_cast<double>(lowest);
    slope_ = 0.0;
    return;
  }
  double mean_t = 0.0, mean_o = 0.0;
  for (size_t i = 0; i < complete; ++i) {
    mean_t += static_cast<double>(buckets_[i].tick_us - reference_tick_us_);
    mean_o += static_cast<double>(buckets_[i].min_offset_us);
  }
  mean_t /= static_cast<double>(complete);
  mean_o /= static_cast<double>(complete);
  double stt = 0.0, sto = 0.0;
  for (size_t i = 0; i < complete; ++i) {
    const double t = static_cast<double>(buckets_[i].tick_us - reference_tick_us_) - mean_t;
    stt += t * t;
    sto += t * (static_cast<double>(buckets_[i].min_offset_us) - mean_o);
  }
  slope_ = std::clamp(stt > 0.0 ? sto / stt : 0.0, -kMaxDrift, kMaxDrift);
  // The line through the minima's mean runs through the middle of their spread; lowered
  // to the lowest residual it is the envelope's lower support line.
  double lowest_residual = 0.0;
  for (size_t i = 0; i < complete; ++i) {
    const double t = static_cast<double>(buckets_[i].tick_us - reference_tick_us_) - mean_t;
    lowest_residual = std::min(lowest_residual, static_cast<double>(buckets_[i].min_offset_us) - mean_o - slope_ * t);
  }
  intercept_ = mean_o - slope_ * mean_t + lowest_residual;
}

std::optional<CrazyflieSample> ParseSampleLine(const std::string& line) {
  std::istringstream in(line);
  std::string tag;
  CrazyflieSample s;
  if (!(in >> tag) || tag != "S") return std::nullopt;
  // Floats as Python repr: "nan" and "inf" must parse too (they are refused later, not here).
  std::string fields[7];
  if (!(in >> s.tick_ms >> s.receive_us)) return std::nullopt;
  for (std::string& field : fields) {
    if (!(in >> field)) return std::nullopt;
  }
  std::string extra;
  if (in >> extra) return std::nullopt;
  double* targets[7] = {&s.x, &s.y, &s.z, &s.yaw_deg, &s.vx, &s.vy, &s.vz};
  for (int i = 0; i < 7; ++i) {
    char* end = nullptr;
    *targets[i] = std::strtod(fields[i].c_str(), &end);
    if (end == fields[i].c_str() || *end != '\0') return std::nullopt;
  }
  return s;
}

double YawDegreesToRadians(double degrees) {
  const double wrapped = geometry::WrapAngle(degrees * std::numbers::pi / 180.0);
  return wrapped == -std::numbers::pi ? std::numbers::pi : wrapped;  // (-pi, pi]
}

CrazyflieOdometry::CrazyflieOdometry(Options options) : options_(options), clock_(options.clock) {
  for (const char* name : {"published", "dropped", "reboots", "repeated", "stale", "refused_non_finite",
                           "refused_out_of_range", "clock_clamped"}) {
    counters_[name] = 0;
  }
}

std::optional<std::string> CrazyflieOdometry::RefusalOf(const CrazyflieSample& s) const {
  for (double v : {s.x, s.y, s.z, s.yaw_deg, s.vx, s.vy, s.vz}) {
    if (!std::isfinite(v)) return "refused_non_finite";
  }
  const double p = options_.max_abs_position_m, v = options_.max_abs_speed_mps;
  if (std::abs(s.x) > p || std::abs(s.y) > p || std::abs(s.z) > p || std::abs(s.vx) > v || std::abs(s.vy) > v ||
      std::abs(s.vz) > v || std::abs(s.yaw_deg) > options_.max_abs_yaw_deg || s.tick_ms < 0 ||
      s.tick_ms >= kTickWrapMs) {
    return "refused_out_of_range";
  }
  return std::nullopt;
}

std::optional<int64_t> CrazyflieOdometry::Unwrap(int64_t tick_ms) {
  if (!in_stream_) {
    in_stream_ = true;
    wraps_ = 0;
    return last_tick_ms_ = tick_ms;
  }
  int64_t unwrapped = tick_ms + wraps_ * kTickWrapMs;
  if (unwrapped < last_tick_ms_ && unwrapped + kTickWrapMs - last_tick_ms_ < kWrapToleranceMs &&
      last_tick_ms_ % kTickWrapMs > kTickWrapMs - kWrapToleranceMs) {
    ++wraps_;
    unwrapped += kTickWrapMs;
  }
  if (unwrapped == last_tick_ms_) {
    ++counters_["repeated"];
    return std::nullopt;
  }
  if (unwrapped < last_tick_ms_) {
    if (last_tick_ms_ - unwrapped < options_.reboot_step_back_ms) {
      ++counters_["stale"];
      return std::nullopt;
    }
    // The drone started again: a new stream on a new clock.
    ++counters_["reboots"];
    clock_.Reset();
    wraps_ = 0;
    have_last_pose_ = false;
    return last_tick_ms_ = tick_ms;
  }
  const int64_t missing = (unwrapped - last_tick_ms_ + options_.period_ms / 2) / options_.period_ms - 1;
  counters_["dropped"] += std::max<int64_t>(0, missing);
  return last_tick_ms_ = unwrapped;
}

std::optional<nanotune_msgs::odometry_t> CrazyflieOdometry::Convert(const CrazyflieSample& sample) {
  if (const auto refusal = RefusalOf(sample)) {
    ++counters_[*refusal];
    return std::nullopt;
  }
  const std::optional<int64_t> tick_ms = Unwrap(sample.tick_ms);
  if (!tick_ms) return std::nullopt;
  int64_t utime = clock_.Map(*tick_ms * 1000, sample.receive_us);
  if (utime <= last_utime_) {
    ++counters_["clock_clamped"];
    utime = last_utime_ + 1;
  }
  last_utime_ = utime;

  nanotune_msgs::odometry_t odometry{};
  odometry.utime = utime;
  odometry.x = sample.x;
  odometry.y = sample.y;
  odometry.z = sample.z;
  odometry.yaw = YawDegreesToRadians(sample.yaw_deg);
  odometry.vx = sample.vx;
  odometry.vy = sample.vy;
  odometry.vz = sample.vz;
  // The firmware's stateEstimate has no yaw rate: the finite difference of the stream's
  // consecutive yaws, 0 for its first sample (as nanotune's own logs write it).
  odometry.yaw_rate = have_last_pose_ && utime > last_pose_utime_
                          ? geometry::WrapAngle(odometry.yaw - last_yaw_rad_) * 1e6 /
                                static_cast<double>(utime - last_pose_utime_)
                          : 0.0;
  have_last_pose_ = true;
  last_yaw_rad_ = odometry.yaw;
  last_pose_utime_ = utime;
  ++counters_["published"];
  return odometry;
}

}  // namespace nanotune::services
