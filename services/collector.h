#pragma once
// Collection on command: samples written to an LCM flight log as they arrive
// (core/data/flight_log.h's FlightLogWriter, so `nanotune flight info`, `finetune`
// and `experiment` read the result), sub-sampled to `rate_hz`, optionally only the
// subject-still frames, until `duration_s` of flight time or `size` frames.
//
// The log appears under its final name when the collection ends. Until then the
// writer's temporary file beside it (util/atomic_file.h) holds every sample offered
// so far: each is handed to the kernel as it is appended, and synced to disk once a
// second of flight time. RecoverPartialCollections() turns what a killed daemon left
// into complete logs on the next start (a sample being written at the kill, or not yet
// synced at a power loss, can be lost; nothing before it).

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "core/data/flight.h"
#include "core/data/flight_log.h"

namespace nanotune::services {

// The operator's statement that the subject holds a pose for a stretch of the
// collection (the paper's cooperative scenario), logged as data::SubjectHold.
struct HoldStatement {
  double start_s = 0.0;     // from the collection's first frame
  double duration_s = 0.0;  // > 0
  geometry::Pose4d pose{1.5, 0.0, 0.0, 0.0};  // H in D: facing the drone, 1.5 m ahead
};

struct CollectOptions {
  double duration_s = 128.0;  // flight time from the first collected frame
  double rate_hz = 4.0;       // <= 0: every frame
  int size = 0;               // stop after this many frames (0: no limit)
  bool still_only = false;    // only frames where the subject is still (needs subject mocap)
  std::vector<HoldStatement> holds;  // in time order, not overlapping
  // Set by the daemon, not an argument: the collection ends (complete, with what it
  // has) when the disk under it has less than this free, checked at every sync.
  double min_free_mb = 0;
};
// Reads {"duration_s", "rate_hz", "size", "still_only", "hold": {"duration_s", "start_s",
// "x", "y", "z", "phi"}} (a hold's pose defaults to facing the drone 1.5 m ahead; "hold"
// may be a list of them, for several poses); throws std::invalid_argument naming a bad
// value.
CollectOptions ParseCollectOptions(const std::string& args_json);

class Collector {
 public:
  // Starts writing to `path` (which must not exist).
  Collector(const std::string& path, const CollectOptions& options);
  ~Collector();

  // Offers one sample; returns true when the collection has just ended (the log is
  // then complete at path()).
  bool Offer(const data::Sample& sample);
  // Ends the collection now (the log is complete at path()).
  void Finish();

  bool finished() const;
  // Why it ended before its duration or size ("" otherwise), e.g. the disk filling.
  std::string stop_reason() const;
  int64_t frames() const;
  // The mean rate of the frames written (Hz; 0 with fewer than two), and what the answer
  // says when it is below rate_hz by more than a tenth: the stream was slower than the
  // rate asked (a 4 Hz camera gives 4 Hz whatever rate_hz says); "" otherwise.
  double achieved_rate_hz() const;
  std::string rate_note() const;
  double progress() const;  // 0..1
  const std::string& path() const { return path_; }

 private:
  bool StillNow(const data::Sample& sample);

  std::string path_;
  CollectOptions options_;
  mutable std::mutex mutex_;
  std::unique_ptr<data::FlightLogWriter> writer_;
  std::optional<int64_t> first_utime_, first_written_utime_, last_utime_, last_sync_utime_;
  size_t holds_logged_ = 0;
  std::optional<data::Sample> previous_subject_;  // for the subject's speed
  int64_t still_since_ = -1;
  double elapsed_s_ = 0.0;
  bool finished_ = false;
  std::string stop_reason_;
};

// Free space for an unprivileged writer on the file system of `path`, in MB (statvfs);
// throws std::runtime_error naming `path` when it cannot be read.
double FreeDiskMb(const std::string& path);

// Turns the partial logs a killed collector left in `dir` into complete logs under the
// names they were being written for (when that name is free) and returns their paths.
// Call it only while no collector writes to `dir` (the daemon holds its state dir).
std::vector<std::string> RecoverPartialCollections(const std::string& dir);

}  // namespace nanotune::services
