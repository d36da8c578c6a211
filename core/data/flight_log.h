#pragma once
// Flights as ordinary LCM log files (lcm-logger's format), one channel per stream.

#include <cstdint>
#include <string>
#include <vector>

#include "core/data/flight.h"

namespace nanotune::data {

// Channel names of a flight log (documented in the README).
struct FlightChannels {
  std::string camera = "NANOTUNE_CAMERA";                // nanotune_msgs.image_t
  std::string odometry = "NANOTUNE_ODOMETRY";            // nanotune_msgs.odometry_t
  std::string drone_mocap = "NANOTUNE_MOCAP_DRONE";      // nanotune_msgs.mocap_pose_t
  std::string subject_mocap = "NANOTUNE_MOCAP_SUBJECT";  // nanotune_msgs.mocap_pose_t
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

// Writes every sample's frame, odometry and (when present) motion-capture poses.
void WriteFlightLog(const Flight& flight, const std::string& path,
                    const FlightChannels& channels = {});

// Reads a flight back; bad events are skipped and reported in `issues`. Throws
// std::runtime_error when the file cannot be read as an LCM log at all.
FlightLogReadResult ReadFlightLog(const std::string& path, const FlightChannels& channels = {});

}  // namespace nanotune::data
