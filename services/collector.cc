#include "services/collector.h"

#include <sys/statvfs.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "core/data/lcm_messages.h"
#include "core/util/atomic_file.h"

namespace nanotune::services {
namespace {
namespace fs = std::filesystem;
// The paper's subject-still criterion (core/data/acquisition.h StillOptions).
constexpr double kStillSpeed = 0.1;
constexpr double kStillDuration = 1.0;
// How often a collection is synced to disk: a power loss costs at most this much
// flight, and a 48 Hz collection does not pay an fdatasync per frame.
constexpr int64_t kSyncPeriodUs = 1'000'000;
}  // namespace

namespace {

double NumberArgument(const nlohmann::json& value, const std::string& name) {
  if (!value.is_number()) throw std::invalid_argument("collect: " + name + " must be a number, got " + value.dump());
  return value.get<double>();
}

HoldStatement ParseHold(const nlohmann::json& args, double collect_duration_s) {
  if (!args.is_object()) {
    throw std::invalid_argument("collect: hold must be an object {\"duration_s\", \"start_s\", \"x\", \"y\", \"z\", "
                                "\"phi\"}, got " + args.dump());
  }
  HoldStatement hold;
  bool have_duration = false;
  for (const auto& [key, value] : args.items()) {
    const std::string name = "hold." + key;
    if (key == "duration_s") {
      hold.duration_s = NumberArgument(value, name);
      have_duration = true;
    } else if (key == "start_s") hold.start_s = NumberArgument(value, name);
    else if (key == "x") hold.pose.x = NumberArgument(value, name);
    else if (key == "y") hold.pose.y = NumberArgument(value, name);
    else if (key == "z") hold.pose.z = NumberArgument(value, name);
    else if (key == "phi") hold.pose.phi = NumberArgument(value, name);
    else throw std::invalid_argument("collect: unknown hold argument \"" + key + "\" (valid: duration_s, start_s, x, y, z, phi)");
  }
  if (!have_duration) throw std::invalid_argument("collect: hold needs duration_s, how long the subject holds the pose");
  if (!(hold.duration_s > 0) || !(hold.start_s >= 0) || !(hold.start_s + hold.duration_s <= collect_duration_s)) {
    throw std::invalid_argument("collect: the hold (start_s " + std::to_string(hold.start_s) + ", duration_s " +
                                std::to_string(hold.duration_s) + ") must lie inside the collection's " +
                                std::to_string(collect_duration_s) + " s, with duration_s > 0");
  }
  if (auto problem = data::HoldProblem({0, 0, hold.pose})) throw std::invalid_argument("collect: hold: " + *problem);
  return hold;
}

}  // namespace

CollectOptions ParseCollectOptions(const std::string& args_json) {
  CollectOptions options;
  const nlohmann::json args = nlohmann::json::parse(args_json.empty() ? "{}" : args_json);
  if (!args.is_object()) throw std::invalid_argument("collect: --args must be a JSON object");
  const nlohmann::json* hold = nullptr;
  for (const auto& [key, value] : args.items()) {
    if (key == "duration_s") options.duration_s = value.get<double>();
    else if (key == "rate_hz") options.rate_hz = value.get<double>();
    else if (key == "size") options.size = value.get<int>();
    else if (key == "still_only") options.still_only = value.get<bool>();
    else if (key == "hold") hold = &value;
    else throw std::invalid_argument("collect: unknown argument \"" + key + "\" (valid: duration_s, rate_hz, size, still_only, hold)");
  }
  if (!(options.duration_s > 0)) throw std::invalid_argument("collect: duration_s must be > 0");
  if (options.size < 0) throw std::invalid_argument("collect: size must be >= 0");
  if (hold != nullptr) {
    for (const nlohmann::json& one : hold->is_array() ? *hold : nlohmann::json::array({*hold})) {
      options.holds.push_back(ParseHold(one, options.duration_s));
      if (options.holds.size() > 1) {
        const HoldStatement& before = options.holds[options.holds.size() - 2];
        if (!(options.holds.back().start_s > before.start_s + before.duration_s)) {
          throw std::invalid_argument("collect: hold " + std::to_string(options.holds.size() - 1) + " (start_s " +
                                      std::to_string(options.holds.back().start_s) +
                                      ") must start after the one before it ends");
        }
      }
    }
  }
  return options;
}

Collector::Collector(const std::string& path, const CollectOptions& options)
    : path_(path), options_(options), writer_(std::make_unique<data::FlightLogWriter>(path)) {}

Collector::~Collector() = default;  // an unfinished writer removes its partial file

bool Collector::StillNow(const data::Sample& sample) {
  if (!sample.subject_truth) {
    previous_subject_.reset();
    still_since_ = -1;
    return false;
  }
  bool slow = false;
  if (previous_subject_) {
    const double dt = (sample.utime - previous_subject_->utime) * 1e-6;
    const auto& a = *previous_subject_->subject_truth;
    const auto& b = *sample.subject_truth;
    const double dist = std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) + (a.z - b.z) * (a.z - b.z));
    slow = dt > 0 && dist / dt <= kStillSpeed;
  }
  if (!slow) still_since_ = sample.utime;
  previous_subject_ = sample;
  previous_subject_->image = cv::Mat();
  return slow && (sample.utime - still_since_) * 1e-6 >= kStillDuration;
}

bool Collector::Offer(const data::Sample& sample) {
  std::lock_guard lock(mutex_);
  if (finished_) return false;
  const bool still = StillNow(sample);
  if (!first_utime_) first_utime_ = sample.utime;
  elapsed_s_ = (sample.utime - *first_utime_) * 1e-6;
  // Each hold is logged at the frame where it begins, so that the log's events stay in
  // time order.
  for (; holds_logged_ < options_.holds.size() && elapsed_s_ >= options_.holds[holds_logged_].start_s; ++holds_logged_) {
    const HoldStatement& hold = options_.holds[holds_logged_];
    const int64_t begin = *first_utime_ + std::llround(hold.start_s * 1e6);
    writer_->AppendHold({begin, begin + std::llround(hold.duration_s * 1e6), hold.pose});
  }
  if (elapsed_s_ > options_.duration_s) {
    writer_->Close();
    finished_ = true;
    return true;
  }
  if (options_.still_only && !still) return false;
  // A frame is due when 1/rate has passed since the last one, less half a 100 Hz
  // frame so that a 4 Hz pick from a 48 Hz stream does not drift to the next frame.
  if (options_.rate_hz > 0 && last_utime_ &&
      (sample.utime - *last_utime_) < static_cast<int64_t>(1e6 / options_.rate_hz) - 5000) {
    return false;
  }
  writer_->Append(sample);
  if (!first_written_utime_) first_written_utime_ = sample.utime;
  last_utime_ = sample.utime;
  if (!last_sync_utime_ || sample.utime - *last_sync_utime_ >= kSyncPeriodUs) {
    writer_->Sync();
    last_sync_utime_ = sample.utime;
    if (options_.min_free_mb > 0) {
      const double free_mb = FreeDiskMb(fs::path(path_).parent_path().string());
      if (free_mb < options_.min_free_mb) {
        stop_reason_ = "stopped early: " + std::to_string(static_cast<int64_t>(free_mb)) + " MB free, below " +
                       std::to_string(static_cast<int64_t>(options_.min_free_mb)) + " MB (min_free_disk_mb)";
        writer_->Close();
        finished_ = true;
        return true;
      }
    }
  }
  if (options_.size > 0 && writer_->samples_written() >= options_.size) {
    writer_->Close();
    finished_ = true;
    return true;
  }
  return false;
}

void Collector::Finish() {
  std::lock_guard lock(mutex_);
  if (finished_) return;
  writer_->Close();
  finished_ = true;
}

bool Collector::finished() const {
  std::lock_guard lock(mutex_);
  return finished_;
}

std::string Collector::stop_reason() const {
  std::lock_guard lock(mutex_);
  return stop_reason_;
}

double FreeDiskMb(const std::string& path) {
  struct statvfs info {};
  if (statvfs(path.c_str(), &info) != 0) throw std::runtime_error("cannot read the free space of " + path);
  return static_cast<double>(info.f_bavail) * static_cast<double>(info.f_frsize) / (1024.0 * 1024.0);
}

int64_t Collector::frames() const {
  std::lock_guard lock(mutex_);
  return writer_->samples_written();
}

double Collector::achieved_rate_hz() const {
  std::lock_guard lock(mutex_);
  const int64_t written = writer_->samples_written();
  if (written < 2 || !first_written_utime_ || *last_utime_ <= *first_written_utime_) return 0.0;
  return (written - 1) / ((*last_utime_ - *first_written_utime_) * 1e-6);
}

std::string Collector::rate_note() const {
  const double achieved = achieved_rate_hz();
  if (options_.rate_hz <= 0 || options_.still_only || achieved <= 0 || achieved >= 0.9 * options_.rate_hz) return "";
  char text[160];
  std::snprintf(text, sizeof text, "the frames came at %.1f Hz, below the %g Hz asked: the stream is slower", achieved,
                options_.rate_hz);
  return text;
}

double Collector::progress() const {
  std::lock_guard lock(mutex_);
  double p = elapsed_s_ / options_.duration_s;
  if (options_.size > 0) p = std::max(p, static_cast<double>(writer_->samples_written()) / options_.size);
  return std::min(1.0, p);
}

std::vector<std::string> RecoverPartialCollections(const std::string& dir) {
  std::vector<std::string> recovered;
  if (!fs::exists(dir)) return recovered;
  // Listed first: recovering writes (and removes) files in `dir`.
  std::vector<fs::path> partial_files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.is_regular_file() && AtomicFile::TargetOfTemporary(entry.path().string())) {
      partial_files.push_back(entry.path());
    }
  }
  std::sort(partial_files.begin(), partial_files.end());
  for (const fs::path& partial : partial_files) {
    const std::string final_path = *AtomicFile::TargetOfTemporary(partial.string());
    if (fs::exists(final_path)) {
      std::cerr << "daemon: " << partial << " is an interrupted collection for " << final_path
                << ", which exists already: left in place\n";
      continue;
    }
    try {
      const data::FlightLogReadResult read = data::ReadFlightLog(partial.string());
      if (!read.flight.samples.empty()) {
        data::WriteFlightLog(read.flight, final_path);
        recovered.push_back(final_path);
        std::cerr << "daemon: recovered " << read.flight.samples.size() << " frames of an interrupted collection into "
                  << final_path << "\n";
      }
      fs::remove(partial);
    } catch (const std::exception& e) {
      std::cerr << "daemon: cannot recover " << partial << ": " << e.what() << " (left in place)\n";
    }
  }
  return recovered;
}

}  // namespace nanotune::services
