#pragma once
// Small pieces the subcommands share: reading flights, guarding output files.

#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>

#include "core/data/flight_log.h"

namespace nanotune::apps {

// Reads a flight log; skipped events are summarised on stderr (the first few named).
inline data::Flight LoadFlight(const std::string& path) {
  data::FlightLogReadResult result = data::ReadFlightLog(path);
  if (!result.issues.empty()) {
    std::cerr << path << ": " << result.issues.size() << " event(s) skipped\n";
    for (size_t k = 0; k < result.issues.size() && k < 3; ++k) {
      const auto& issue = result.issues[k];
      std::cerr << "  " << issue.channel << " @ " << issue.utime << ": " << issue.message << "\n";
    }
  }
  if (result.flight.samples.empty()) throw std::runtime_error(path + ": no usable frames");
  return std::move(result.flight);
}

// Throws before any work when `path` exists and overwriting was not asked for, so
// nothing already saved is lost.
inline void CheckOutputPath(const std::string& path, bool force) {
  if (std::filesystem::exists(path) && !force) {
    throw std::invalid_argument(path + " exists; pass --force to overwrite it");
  }
}

}  // namespace nanotune::apps
