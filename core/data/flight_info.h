#pragma once
// Summary statistics of a flight: what `nanotune flight info` prints. Shows at a
// glance whether a log is usable for fine-tuning: how many frames over how long,
// which channels at which rates, what the labels span, and where the subject stands
// still (the paper's subject-still fine-tuning subset is drawn from such intervals).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/data/acquisition.h"
#include "core/data/flight.h"
#include "core/data/flight_log.h"

namespace nanotune::data {

// Events of one channel of a log (every channel, also ones a Flight does not use).
struct ChannelStats {
  std::string name;
  int64_t events = 0;
  int64_t first_utime = 0;  // event timestamps, microseconds
  int64_t last_utime = 0;
  // Events per second over the channel's own time span; 0 with fewer than two events.
  double rate_hz() const;
};

struct ValueRange {
  double min = 0.0;
  double max = 0.0;
};

// The span of each label output over the samples that have a label.
struct LabelRanges {
  ValueRange x, y, z, phi;
};

// Samples first..last (inclusive) during which the subject stood still (as defined
// by data::SubjectStillRuns; empty when some frame lacks the subject's mocap).
struct StillInterval {
  int64_t start_utime = 0;
  int64_t end_utime = 0;
  int frames = 0;
  double duration_s() const { return (end_utime - start_utime) * 1e-6; }
};

struct FlightInfo {
  std::string name;
  int64_t frames = 0;
  double duration_s = 0.0;
  int64_t first_utime = 0;
  int64_t last_utime = 0;
  double frame_rate_hz = 0.0;  // (frames - 1) / duration
  int64_t frames_with_drone_truth = 0;
  int64_t frames_with_subject_truth = 0;
  int64_t frames_with_label = 0;
  std::optional<LabelRanges> label_ranges;  // when any sample has a label
  std::vector<StillInterval> still_intervals;
  double still_duration_s = 0.0;   // sum over still_intervals
  std::vector<ChannelStats> channels;  // from the log, in order of first appearance
  std::vector<LogIssue> issues;        // from reading the log
};

// The subject-still runs of core/data/acquisition.h (speed and turn rate bounds, a
// minimum duration) as time intervals; none when a sample lacks subject truth.
std::vector<StillInterval> FindStillIntervals(const Flight& flight, const StillOptions& options = {});

// Everything but `channels` and `issues`, from the samples alone.
FlightInfo SummarizeFlight(const Flight& flight);

// Event counts and time spans of every channel of an LCM log; damage goes to `issues`.
std::vector<ChannelStats> SummarizeLogChannels(const std::string& path,
                                               std::vector<LogIssue>& issues);

// Reads a flight log and summarises it, channels and reading issues included.
// Throws like ReadFlightLog.
FlightInfo ReadFlightInfo(const std::string& path, const FlightChannels& channels = {});

}  // namespace nanotune::data
