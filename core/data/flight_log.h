#pragma once
// Flights as ordinary LCM log files (lcm-logger's format), one channel per stream.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/data/flight.h"

namespace nanotune::data {

// Channel names of a flight log (documented in the README).
struct FlightChannels {
  std::string camera = "NANOTUNE_CAMERA";                // nanotune_msgs.image_t
  std::string odometry = "NANOTUNE_ODOMETRY";            // nanotune_msgs.odometry_t
  std::string drone_mocap = "NANOTUNE_MOCAP_DRONE";      // nanotune_msgs.mocap_pose_t
  std::string subject_mocap = "NANOTUNE_MOCAP_SUBJECT";  // nanotune_msgs.mocap_pose_t
  std::string hold = "NANOTUNE_HOLD";                    // nanotune_msgs.subject_hold_t
};

// A problem found while reading a log: which event, and what was wrong with it.
struct LogIssue {
  std::string channel;
  int64_t utime = 0;
  std::string message;
};

struct FlightLogReadResult {
  Flight flight;                 // the usable samples
  std::vector<LogIssue> issues;  // events skipped, with the reason
};

// Writes every sample's frame, odometry and (when present) motion-capture poses, and
// each of the flight's holds before the first sample it covers.
// All events of a sample carry its utime as message utime and event timestamp;
// odometry velocities are finite differences (docs/flight_logs.md). Throws
// std::runtime_error naming `path` when it already exists; writes to a temporary
// name beside it and renames, so a failed write leaves no file at `path`. Throws
// std::invalid_argument for a sample that could not be read back as it is: a frame
// that is not CV_8UC1 kFrameHeight x kFrameWidth, a non-finite pose, or utimes that
// do not strictly increase; a hold with a HoldProblem, or holds out of order or
// overlapping; and for empty or repeated channel names.
void WriteFlightLog(const Flight& flight, const std::string& path,
                    const FlightChannels& channels = {});

// Writes a flight log sample by sample, for flights too long to hold in memory:
// the same events and checks as WriteFlightLog. The log appears under `path` only
// when Close() succeeds; a writer destroyed before that removes its partial file.
// Each appended sample is handed to the kernel before Append returns, so a process
// killed mid-collection leaves every earlier sample in its temporary file (named as
// util/atomic_file.h's AtomicFile::TargetOfTemporary recognises), and Sync() puts
// them on disk as well, for a machine that loses power.
class FlightLogWriter {
 public:
  // Throws like WriteFlightLog when `path` exists or cannot be created.
  explicit FlightLogWriter(const std::string& path, const FlightChannels& channels = {});
  ~FlightLogWriter();
  FlightLogWriter(const FlightLogWriter&) = delete;
  FlightLogWriter& operator=(const FlightLogWriter&) = delete;

  // Throws std::invalid_argument for a sample WriteFlightLog would refuse (its utime
  // must be after the previous sample's); nothing of it is written then.
  void Append(const Sample& sample);
  // Logs the operator's hold statement now (event time: its utime_begin). Throws
  // std::invalid_argument for a hold with a HoldProblem (core/data/lcm_messages.h).
  void AppendHold(const SubjectHold& hold);
  // Waits until what was appended is on disk (fdatasync).
  void Sync();
  // Flushes and moves the log to `path`.
  void Close();
  int64_t samples_written() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

// Reads a flight back; bad events are skipped and reported in `issues`. Throws
// std::runtime_error when the file cannot be read as an LCM log at all.
// Odometry and motion capture are matched to a frame at its exact utime, else the
// latest event at most 50 ms before it; a frame without odometry is skipped and
// reported. The label is recomputed as drone_truth.Between(subject_truth). Holds are
// kept in order of utime_begin; one with a HoldProblem, or overlapping an earlier one,
// is skipped and reported. The flight's name is the file name without its extension.
FlightLogReadResult ReadFlightLog(const std::string& path, const FlightChannels& channels = {});

// One event of an LCM log, as stored in the file. `channel` and `data` point into
// the reader's buffer and are valid only during the visit.
struct LogEventView {
  std::string_view channel;
  int64_t timestamp = 0;    // the event's timestamp, microseconds
  const uint8_t* data = nullptr;
  int32_t size = 0;         // bytes in data
  int64_t file_offset = 0;  // where the event's header starts in the file
};

// Calls `visit` for every readable event of the LCM log at `path`, in file order
// (all channels). A damaged or truncated stretch is skipped, reading resumes at the
// next intact event header, and one LogIssue per stretch goes to `issues`, naming
// the channel and timestamp of the last good event before it. Throws
// std::runtime_error naming the file when it cannot be opened or does not start
// with an LCM event header. An empty file is an empty log.
void ForEachLogEvent(const std::string& path, const std::function<void(const LogEventView&)>& visit,
                     std::vector<LogIssue>& issues);

// The PNG file name of a frame: its utime, zero-padded to 12 digits ("000001234567.png").
std::string FramePngName(int64_t utime);

// Writes every sample's frame as an 8-bit gray PNG named FramePngName(utime) into
// `dir` (created when missing); returns the number of files written. Unless
// `overwrite`, throws std::runtime_error naming the first file that already exists,
// before writing anything.
int WriteFramePngs(const Flight& flight, const std::string& dir, bool overwrite);

}  // namespace nanotune::data
