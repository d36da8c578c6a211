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
#include <chrono>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/data/lcm_messages.h"
#include "core/geometry/pose4.h"
#include "nanotune_msgs/daemon_answer_t.hpp"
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
  kTimeJump,          // utime too far after the previous message (TimeOrderGuard)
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



// Message times are microseconds after 1970 and at most 2^53 (the year 2255): every
// difference of two of them fits in an int64 and is exact in a double.
inline constexpr int64_t kMaxMessageUtime = int64_t{1} << 53;

struct TimeOrderOptions {
  // A utime further than this after the last accepted one is not taken as the next
  // message of the stream (one far-future message must not hold a channel). Ten
  // minutes: a stream paused for less (a battery change, a log replayed with gaps)
  // goes on at once; after a longer gap it is taken again within resync_s.
  int64_t max_forward_jump_us = 600'000'000;
  // Messages that the stream refuses but that follow each other in order for this long
  // (and at least `resync_messages` of them) are a new stream: a camera or bridge
  // restart, a clock step. The guard then follows them.
  double resync_s = 1.0;
  int resync_messages = 3;
};

// Keeps a channel's utimes strictly increasing, and resynchronises (thread-safe): a
// message is accepted when its utime is after the last accepted one by at most
// max_forward_jump_us; other messages are refused, but when the refused ones form a
// stream of their own (in order, no big jumps) for resync_s of arrival time, the guard
// takes that stream from its latest message on. A single outlying message (2^63 - 1,
// a clock step back) therefore costs at most about a second of the channel; a
// refused message that is not part of the candidate stream starts a new candidate, so
// interleaving two streams keeps the one accepted first.
class TimeOrderGuard {
 public:
  using Clock = std::chrono::steady_clock;
  enum class Verdict {
    kAccepted,       // the next message of the stream
    kNewStream,      // accepted: the refused messages before it were a new stream
    kBackwards,      // refused: not after the last accepted one
    kJump,           // refused: too far after the last accepted one
  };
  explicit TimeOrderGuard(TimeOrderOptions options = {}) : options_(options) {}
  Verdict Check(int64_t utime, Clock::time_point arrival);
  Verdict Check(int64_t utime) { return Check(utime, Clock::now()); }
  // True when Check accepts `utime` now (kAccepted or kNewStream).
  bool Accept(int64_t utime) { return Accepted(Check(utime)); }
  static bool Accepted(Verdict verdict) { return verdict == Verdict::kAccepted || verdict == Verdict::kNewStream; }
  void Reset();
  int64_t new_streams() const;

 private:
  struct Candidate {
    int64_t last;
    Clock::time_point since;
    int messages;
  };
  // True when `next` follows `previous` in one stream: after it, by at most the jump.
  bool Follows(int64_t previous, int64_t next) const;

  TimeOrderOptions options_;
  mutable std::mutex mutex_;
  std::optional<int64_t> last_;
  std::optional<Candidate> candidate_;
  int64_t new_streams_ = 0;
};

}  // namespace nanotune::services
