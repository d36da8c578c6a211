#pragma once
// Message intake and validation: every LCM message the daemon receives is checked
// here before anything else sees it. LCM's generated decoders trust the length
// fields they read (a zero or negative string length, or a huge array size, makes
// them allocate or read out of bounds), so the wire layout of each message is walked
// first and every length checked against the bytes really received. A message that
// fails any check is rejected and counted by cause; the first rejection of each
// cause is logged (once, so a hostile sender cannot flood the log).

#include <array>
#include <atomic>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/data/lcm_messages.h"
#include "core/geometry/pose4.h"
#include "nanotune_msgs/daemon_command_t.hpp"
#include "nanotune_msgs/daemon_status_t.hpp"
#include "nanotune_msgs/image_t.hpp"
#include "nanotune_msgs/mocap_pose_t.hpp"
#include "nanotune_msgs/odometry_t.hpp"
#include "nanotune_msgs/pose_estimate_t.hpp"

namespace nanotune::services {

// Why a message was rejected or a frame dropped (names in RejectCauseName).
enum class RejectCause : int {
  kTruncated,         // fewer bytes than the message's own layout says
  kOversized,         // bytes left over after the message
  kWrongFingerprint,  // not the type this channel carries
  kUndecodable,       // a length field that cannot be right (negative, zero string, ...)
  kWrongFormat,       // decodable but not a 160x96 GRAY8 frame, unknown mocap body, ...
  kNotFinite,         // NaN or infinite field
  kTimeBackwards,     // utime not after the previous message on the channel
  kQueueFull,         // frame dropped: inference busy and its queue full
  kNoOdometry,        // frame without odometry within 50 ms (not collected, no health pair)
  kNonFinitePose,     // the model produced a NaN: no pose published
  kUnsigned,          // command without a tag while a key is required
  kBadTag,            // command whose HMAC does not verify
  kStale,             // command send time outside the window
  kReplayed,          // command nonce seen before
  kBadCommand,        // unknown command or bad arguments
  kBusy,              // command refused: the same kind of job is running
  kCount
};
inline constexpr int kRejectCauseCount = static_cast<int>(RejectCause::kCount);
const char* RejectCauseName(RejectCause cause);

// Counts rejections by cause (thread-safe) and logs the first of each cause.
class RejectCounter {
 public:
  explicit RejectCounter(bool log = true) : log_(log) {}
  void Count(RejectCause cause, std::string_view channel, std::string_view detail);
  int64_t count(RejectCause cause) const { return counts_[static_cast<int>(cause)].load(); }
  int64_t total() const;
  // (cause name, count) for every cause counted at least once, in enum order.
  std::vector<std::pair<std::string, int64_t>> NonZero() const;

 private:
  bool log_;
  std::array<std::atomic<int64_t>, kRejectCauseCount> counts_{};
  std::array<std::atomic<bool>, kRejectCauseCount> logged_{};
};

// Decodes `T` from exactly `size` bytes after checking its wire layout; on failure
// returns nullopt and sets `cause`. Specialised for every nanotune_msgs type.
template <typename T>
std::optional<T> DecodeChecked(const void* data, int size, RejectCause* cause);

// Checks a decoded message's contents. Returns the cause, or nullopt when usable.
// The message <-> value mapping (FrameImage, OdometryPose, ...) is core/data/lcm_messages.h.
std::optional<RejectCause> ValidateFrame(const nanotune_msgs::image_t& message, std::string* detail);
std::optional<RejectCause> ValidateOdometry(const nanotune_msgs::odometry_t& message, std::string* detail);
std::optional<RejectCause> ValidateMocap(const nanotune_msgs::mocap_pose_t& message, std::string* detail);



// Rejects a utime that does not strictly increase on a channel (thread-safe).
class TimeOrderGuard {
 public:
  // True (and remembers it) when `utime` is after the last accepted one.
  bool Accept(int64_t utime);
  void Reset();

 private:
  std::mutex mutex_;
  std::optional<int64_t> last_;
};

}  // namespace nanotune::services
