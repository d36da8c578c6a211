#include "core/data/flight_info.h"

#include "core/data/acquisition.h"

#include <algorithm>
#include <cmath>
#include <map>

namespace nanotune::data {
namespace {

void Extend(ValueRange& range, double value, bool first) {
  range.min = first ? value : std::min(range.min, value);
  range.max = first ? value : std::max(range.max, value);
}

}  // namespace

double ChannelStats::rate_hz() const {
  if (events < 2 || last_utime <= first_utime) return 0.0;
  return (events - 1) / ((last_utime - first_utime) * 1e-6);
}

std::vector<StillInterval> FindStillIntervals(const Flight& flight, const StillOptions& options) {
  // One definition of "still" for the whole project: the protocol's, which needs the
  // subject's motion capture on every frame.
  for (const Sample& sample : flight.samples) {
    if (!sample.subject_truth) return {};
  }
  std::vector<StillInterval> intervals;
  for (const FrameRun& run : SubjectStillRuns(flight, options)) {
    intervals.push_back({flight.samples[run.begin].utime, flight.samples[run.end - 1].utime, run.end - run.begin});
  }
  return intervals;
}

FlightInfo SummarizeFlight(const Flight& flight) {
  FlightInfo info;
  info.name = flight.name;
  info.frames = static_cast<int64_t>(flight.samples.size());
  info.duration_s = flight.duration_s();
  if (!flight.samples.empty()) {
    info.first_utime = flight.samples.front().utime;
    info.last_utime = flight.samples.back().utime;
  }
  if (info.duration_s > 0.0) info.frame_rate_hz = (info.frames - 1) / info.duration_s;
  LabelRanges ranges;
  for (const Sample& sample : flight.samples) {
    info.frames_with_drone_truth += sample.drone_truth.has_value();
    info.frames_with_subject_truth += sample.subject_truth.has_value();
    if (!sample.label) continue;
    const bool first = info.frames_with_label == 0;
    Extend(ranges.x, sample.label->x, first);
    Extend(ranges.y, sample.label->y, first);
    Extend(ranges.z, sample.label->z, first);
    Extend(ranges.phi, sample.label->phi, first);
    ++info.frames_with_label;
  }
  if (info.frames_with_label > 0) info.label_ranges = ranges;
  info.still_intervals = FindStillIntervals(flight);
  for (const StillInterval& interval : info.still_intervals) {
    info.still_duration_s += interval.duration_s();
  }
  return info;
}

std::vector<ChannelStats> SummarizeLogChannels(const std::string& path,
                                               std::vector<LogIssue>& issues) {
  std::vector<ChannelStats> channels;
  std::map<std::string, size_t, std::less<>> index;
  ForEachLogEvent(
      path,
      [&](const LogEventView& event) {
        auto it = index.find(event.channel);
        if (it == index.end()) {
          it = index.emplace(std::string(event.channel), channels.size()).first;
          channels.push_back({it->first, 0, event.timestamp, event.timestamp});
        }
        ChannelStats& stats = channels[it->second];
        ++stats.events;
        stats.first_utime = std::min(stats.first_utime, event.timestamp);
        stats.last_utime = std::max(stats.last_utime, event.timestamp);
      },
      issues);
  return channels;
}

FlightInfo ReadFlightInfo(const std::string& path, const FlightChannels& channels) {
  FlightLogReadResult read = ReadFlightLog(path, channels);
  FlightInfo info = SummarizeFlight(read.flight);
  info.issues = std::move(read.issues);
  // Damage was reported by ReadFlightLog already; the second pass only counts.
  std::vector<LogIssue> repeated;
  info.channels = SummarizeLogChannels(path, repeated);
  return info;
}

}  // namespace nanotune::data
