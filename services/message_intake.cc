#include "services/message_intake.h"

#include <cmath>
#include <cstring>
#include <iostream>

#include "core/data/flight.h"

namespace nanotune::services {
namespace {

// The wire layout of an LCM message, one letter per field: 'h' the 8-byte type
// fingerprint, '1'/'4'/'8' fixed-size fields, 's' a string (int32 length including
// its NUL, then the bytes), 'n' an int32 element count that a following 'B' (bytes),
// 'S' (strings) or 'L' (int64s) uses.
bool WalkLayout(std::string_view layout, int64_t expected_hash, const uint8_t* data, int size,
                RejectCause* cause) {
  int64_t pos = 0;
  int64_t count = 0;
  auto need = [&](int64_t bytes) {
    if (bytes < 0 || pos + bytes > size) {
      *cause = RejectCause::kTruncated;
      return false;
    }
    return true;
  };
  auto read_int32 = [&](int32_t* value) {
    if (!need(4)) return false;
    const uint8_t* p = data + pos;
    *value = static_cast<int32_t>((uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | p[3]);
    pos += 4;
    return true;
  };
  auto read_string = [&]() {
    int32_t length = 0;
    if (!read_int32(&length)) return false;
    if (length < 1) {  // the length counts the NUL: 0 or less cannot be a string
      *cause = RejectCause::kUndecodable;
      return false;
    }
    if (!need(length)) return false;
    // A C string on the wire: one NUL, the last byte. An earlier NUL would cut the
    // string where LCM's encoder (strlen) stops, so it could not be sent on as read.
    if (data[pos + length - 1] != 0 || std::memchr(data + pos, 0, length - 1) != nullptr) {
      *cause = RejectCause::kUndecodable;
      return false;
    }
    pos += length;
    return true;
  };
  for (char field : layout) {
    switch (field) {
      case 'h': {
        if (!need(8)) return false;
        uint64_t hash = 0;
        for (int k = 0; k < 8; ++k) hash = (hash << 8) | data[pos + k];
        if (static_cast<int64_t>(hash) != expected_hash) {
          *cause = RejectCause::kWrongFingerprint;
          return false;
        }
        pos += 8;
        break;
      }
      case '1': case '4': case '8':
        if (!need(field - '0')) return false;
        pos += field - '0';
        break;
      case 's':
        if (!read_string()) return false;
        break;
      case 'n': {
        int32_t n = 0;
        if (!read_int32(&n)) return false;
        if (n < 0) {
          *cause = RejectCause::kUndecodable;
          return false;
        }
        count = n;
        break;
      }
      case 'B':
        if (!need(count)) return false;
        pos += count;
        break;
      case 'S':
        for (int64_t k = 0; k < count; ++k) {
          if (!read_string()) return false;
        }
        break;
      case 'L':
        if (!need(8 * count)) return false;
        pos += 8 * count;
        break;
      default:
        std::abort();  // a layout string below is wrong
    }
  }
  if (pos != size) {
    *cause = RejectCause::kOversized;
    return false;
  }
  return true;
}

template <typename T>
std::optional<T> DecodeWithLayout(std::string_view layout, const void* data, int size, RejectCause* cause) {
  if (data == nullptr || size < 0) {
    *cause = RejectCause::kTruncated;
    return std::nullopt;
  }
  if (!WalkLayout(layout, T::getHash(), static_cast<const uint8_t*>(data), size, cause)) return std::nullopt;
  T message;
  if (message.decode(data, 0, size) != size) {  // the walk makes this unreachable
    *cause = RejectCause::kUndecodable;
    return std::nullopt;
  }
  return message;
}

bool AllFinite(std::initializer_list<double> values) {
  for (double v : values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

// Refuses a utime outside (0, kMaxMessageUtime], so that no later difference overflows.
bool UtimeOutOfRange(const char* what, int64_t utime, std::string* detail) {
  if (utime > 0 && utime <= kMaxMessageUtime) return false;
  *detail = std::string(what) + " utime " + std::to_string(utime) + " outside (0, 2^53]";
  return true;
}

}  // namespace

const char* RejectCauseName(RejectCause cause) {
  switch (cause) {
    case RejectCause::kTruncated: return "truncated";
    case RejectCause::kOversized: return "oversized";
    case RejectCause::kWrongFingerprint: return "wrong_fingerprint";
    case RejectCause::kUndecodable: return "undecodable";
    case RejectCause::kWrongFormat: return "wrong_format";
    case RejectCause::kNotFinite: return "not_finite";
    case RejectCause::kTimeBackwards: return "time_backwards";
    case RejectCause::kTimeJump: return "time_jump";
    case RejectCause::kQueueFull: return "queue_full";
    case RejectCause::kNoOdometry: return "no_odometry";
    case RejectCause::kNonFinitePose: return "non_finite_pose";
    case RejectCause::kUnsigned: return "unsigned_command";
    case RejectCause::kBadTag: return "bad_tag";
    case RejectCause::kStale: return "stale_command";
    case RejectCause::kReplayed: return "replayed_command";
    case RejectCause::kBadCommand: return "bad_command";
    case RejectCause::kBusy: return "busy";
    case RejectCause::kCount: break;
  }
  return "unknown";
}

void RejectCounter::Count(RejectCause cause, std::string_view channel, std::string_view detail) {
  const int k = static_cast<int>(cause);
  counts_[k].fetch_add(1);
  if (log_ && !logged_[k].exchange(true)) {
    std::cerr << "daemon: rejected a message on " << channel << " (" << RejectCauseName(cause)
              << (detail.empty() ? "" : ": ") << detail
              << "); further rejections of this cause are only counted\n";
  }
}

int64_t RejectCounter::total() const {
  int64_t sum = 0;
  for (const auto& c : counts_) sum += c.load();
  return sum;
}

std::vector<std::pair<std::string, int64_t>> RejectCounter::NonZero() const {
  std::vector<std::pair<std::string, int64_t>> out;
  for (int k = 0; k < kRejectCauseCount; ++k) {
    if (const int64_t n = counts_[k].load(); n > 0) out.emplace_back(RejectCauseName(static_cast<RejectCause>(k)), n);
  }
  return out;
}

// Layouts follow the .lcm files field by field (lcm_types/).
template <>
std::optional<nanotune_msgs::image_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::image_t>("h884444nB", data, size, cause);
}
template <>
std::optional<nanotune_msgs::odometry_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::odometry_t>("h888888888", data, size, cause);
}
template <>
std::optional<nanotune_msgs::mocap_pose_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::mocap_pose_t>("h8s888888", data, size, cause);
}
template <>
std::optional<nanotune_msgs::daemon_command_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::daemon_command_t>("h8sssnB", data, size, cause);
}
template <>
std::optional<nanotune_msgs::daemon_answer_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::daemon_answer_t>("h8ssssssnB", data, size, cause);
}
template <>
std::optional<nanotune_msgs::pose_estimate_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::pose_estimate_t>("h88888s88", data, size, cause);
}
template <>
std::optional<nanotune_msgs::daemon_status_t> DecodeChecked(const void* data, int size, RejectCause* cause) {
  return DecodeWithLayout<nanotune_msgs::daemon_status_t>("h8s1ss88nSL84818ssssss", data, size, cause);
}

std::optional<RejectCause> ValidateFrame(const nanotune_msgs::image_t& m, std::string* detail) {
  if (auto problem = data::FrameMessageProblem(m)) {
    *detail = "frame " + *problem;
    return RejectCause::kWrongFormat;
  }
  if (UtimeOutOfRange("frame", m.utime, detail)) return RejectCause::kWrongFormat;
  return std::nullopt;
}

namespace {

// NaN anywhere is kNotFinite; a finite pose beyond the physical bounds is kWrongFormat.
std::optional<RejectCause> ValidatePose(const char* what, const geometry::Pose4d& pose,
                                        std::initializer_list<double> other_fields, std::string* detail) {
  if (!AllFinite(other_fields)) {
    *detail = std::string(what) + " with a NaN or infinite field";
    return RejectCause::kNotFinite;
  }
  if (auto problem = data::PoseProblem(pose)) {
    *detail = std::string(what) + ": " + *problem;
    return AllFinite({pose.x, pose.y, pose.z, pose.phi}) ? RejectCause::kWrongFormat : RejectCause::kNotFinite;
  }
  return std::nullopt;
}

}  // namespace

std::optional<RejectCause> ValidateOdometry(const nanotune_msgs::odometry_t& m, std::string* detail) {
  if (auto bad = ValidatePose("odometry", data::OdometryPose(m), {m.vx, m.vy, m.vz, m.yaw_rate}, detail)) return bad;
  if (UtimeOutOfRange("odometry", m.utime, detail)) return RejectCause::kWrongFormat;
  return std::nullopt;
}

std::optional<RejectCause> ValidateMocap(const nanotune_msgs::mocap_pose_t& m, std::string* detail) {
  if (auto bad = ValidatePose("mocap pose", data::MocapPose(m), {m.roll, m.pitch}, detail)) return bad;
  if (UtimeOutOfRange("mocap pose", m.utime, detail)) return RejectCause::kWrongFormat;
  return std::nullopt;
}

bool TimeOrderGuard::Follows(int64_t previous, int64_t next) const {
  if (next <= previous) return false;
  int64_t step;
  return !__builtin_sub_overflow(next, previous, &step) && step <= options_.max_forward_jump_us;
}

TimeOrderGuard::Verdict TimeOrderGuard::Check(int64_t utime, Clock::time_point arrival) {
  std::lock_guard lock(mutex_);
  if (!last_ || Follows(*last_, utime)) {
    last_ = utime;
    candidate_.reset();
    return Verdict::kAccepted;
  }
  const Verdict refusal = utime <= *last_ ? Verdict::kBackwards : Verdict::kJump;
  if (!candidate_ || !Follows(candidate_->last, utime)) {
    candidate_ = Candidate{utime, arrival, 1};
    return refusal;
  }
  candidate_->last = utime;
  ++candidate_->messages;
  if (candidate_->messages >= options_.resync_messages &&
      std::chrono::duration<double>(arrival - candidate_->since).count() >= options_.resync_s) {
    last_ = utime;
    candidate_.reset();
    ++new_streams_;
    return Verdict::kNewStream;
  }
  return refusal;
}

void TimeOrderGuard::Reset() {
  std::lock_guard lock(mutex_);
  last_.reset();
  candidate_.reset();
}

int64_t TimeOrderGuard::new_streams() const {
  std::lock_guard lock(mutex_);
  return new_streams_;
}

}  // namespace nanotune::services
