// `nanotune flight info FILE [--json]` and `nanotune flight frames FILE --out DIR`:
// look into a flight log (docs/flight_logs.md).
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/flight_info.h"
#include "core/data/flight_log.h"

namespace nanotune::apps {
namespace {

using nlohmann::json;

json RangeJson(const data::ValueRange& range) { return {{"min", range.min}, {"max", range.max}}; }

json InfoJson(const std::string& path, const data::FlightInfo& info) {
  json channels = json::object();
  for (const data::ChannelStats& channel : info.channels) {
    channels[channel.name] = {{"events", channel.events},
                              {"rate_hz", channel.rate_hz()},
                              {"first_utime", channel.first_utime},
                              {"last_utime", channel.last_utime}};
  }
  json still = json::array();
  for (const data::StillInterval& interval : info.still_intervals) {
    still.push_back({{"start_utime", interval.start_utime},
                     {"end_utime", interval.end_utime},
                     {"duration_s", interval.duration_s()},
                     {"frames", interval.frames}});
  }
  json issues = json::array();
  for (const data::LogIssue& issue : info.issues) {
    issues.push_back({{"channel", issue.channel}, {"utime", issue.utime}, {"message", issue.message}});
  }
  json labels = nullptr;
  if (info.label_ranges) {
    labels = {{"x", RangeJson(info.label_ranges->x)},
              {"y", RangeJson(info.label_ranges->y)},
              {"z", RangeJson(info.label_ranges->z)},
              {"phi", RangeJson(info.label_ranges->phi)}};
  }
  return {{"file", path},
          {"name", info.name},
          {"frames", info.frames},
          {"duration_s", info.duration_s},
          {"first_utime", info.first_utime},
          {"last_utime", info.last_utime},
          {"frame_rate_hz", info.frame_rate_hz},
          {"frames_with_drone_truth", info.frames_with_drone_truth},
          {"frames_with_subject_truth", info.frames_with_subject_truth},
          {"frames_with_label", info.frames_with_label},
          {"label_ranges", labels},
          {"still_intervals", still},
          {"still_duration_s", info.still_duration_s},
          {"still_criterion", {{"max_speed_mps", data::StillOptions{}.max_speed_mps},
                               {"max_turn_rate_radps", data::StillOptions{}.max_turn_rate_radps},
                               {"min_duration_s", data::StillOptions{}.min_duration_s}}},
          {"channels", channels},
          {"issues", issues}};
}

void PrintInfo(const std::string& path, const data::FlightInfo& info) {
  std::printf("%s: %lld frames over %.3f s (%.3f Hz)\n", path.c_str(),
              static_cast<long long>(info.frames), info.duration_s, info.frame_rate_hz);
  std::printf("  with drone mocap %lld, subject mocap %lld, label %lld\n",
              static_cast<long long>(info.frames_with_drone_truth),
              static_cast<long long>(info.frames_with_subject_truth),
              static_cast<long long>(info.frames_with_label));
  std::printf("channels:\n");
  for (const data::ChannelStats& channel : info.channels) {
    std::printf("  %-28s %8lld events  %9.3f Hz\n", channel.name.c_str(),
                static_cast<long long>(channel.events), channel.rate_hz());
  }
  if (info.label_ranges) {
    const data::LabelRanges& r = *info.label_ranges;
    std::printf("label ranges: x [%.3f, %.3f] m, y [%.3f, %.3f] m, z [%.3f, %.3f] m, "
                "phi [%.3f, %.3f] rad\n",
                r.x.min, r.x.max, r.y.min, r.y.max, r.z.min, r.z.max, r.phi.min, r.phi.max);
  }
  const data::StillOptions still;
  std::printf("subject still (speed <= %.2f m/s, turning <= %.2f rad/s, for >= %.1f s): %zu intervals, %.3f s\n",
              still.max_speed_mps, still.max_turn_rate_radps, still.min_duration_s, info.still_intervals.size(),
              info.still_duration_s);
  for (const data::StillInterval& interval : info.still_intervals) {
    std::printf("  utime %lld .. %lld  (%.3f s, %d frames)\n",
                static_cast<long long>(interval.start_utime),
                static_cast<long long>(interval.end_utime), interval.duration_s(),
                interval.frames);
  }
  if (!info.issues.empty()) std::printf("issues: %zu\n", info.issues.size());
  for (const data::LogIssue& issue : info.issues) {
    std::printf("  %s @ %lld: %s\n", issue.channel.c_str(), static_cast<long long>(issue.utime),
                issue.message.c_str());
  }
}

CommandRunner SetupFlightInfo(CLI::App& command) {
  auto path = std::make_shared<std::string>();
  auto as_json = std::make_shared<bool>(false);
  command.add_option("file", *path, "Flight log (.lcmlog)")->required();
  command.add_flag("--json", *as_json, "Print one JSON object");
  return [path, as_json]() {
    const data::FlightInfo info = data::ReadFlightInfo(*path);
    if (*as_json) {
      std::cout << DumpJson(InfoJson(*path, info)) << "\n";
    } else {
      PrintInfo(*path, info);
    }
    return 0;
  };
}

CommandRunner SetupFrames(CLI::App& command) {
  auto path = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto force = std::make_shared<bool>(false);
  command.add_option("file", *path, "Flight log (.lcmlog)")->required();
  command.add_option("--out", *out, "Folder for the PNG frames (created if missing)")->required();
  command.add_flag("--force", *force, "Overwrite PNG files that already exist");
  return [path, out, force]() {
    const data::FlightLogReadResult read = data::ReadFlightLog(*path);
    for (const data::LogIssue& issue : read.issues) {
      std::cerr << "warning: " << issue.channel << " @ " << issue.utime << ": " << issue.message
                << "\n";
    }
    const int written = data::WriteFramePngs(read.flight, *out, *force);
    std::cout << "wrote " << written << " frames to " << *out << "\n";
    return 0;
  };
}

CommandRunner SetupFlight(CLI::App& flight) {
  return AddSubcommands(
      flight, {{"info", "Frames, duration, channels and rates, label ranges, subject-still intervals", SetupFlightInfo},
               {"frames", "Write every frame as a PNG named by utime", SetupFrames}});
}

NANOTUNE_REGISTER_COMMAND("flight", "Inspect flight logs (info, frames)", SetupFlight);

}  // namespace
}  // namespace nanotune::apps
