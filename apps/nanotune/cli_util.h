#pragma once
// Small pieces the subcommands share: reading flights, guarding output files, and the
// one validator of numeric flags (finite, bounded, stated in plain numbers).

#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/train/learning_rate.h"
#include "core/util/atomic_file.h"

namespace nanotune::apps {

// Threads a compute command may ask for: OpenMP fails (or crashes) far above this.
inline constexpr int kMaxThreads = 256;

// A bound as a person writes it: 1000000, 0.5, 1e-08 (never 310 digits).
inline std::string PlainNumber(double value) {
  if (value == std::floor(value) && std::abs(value) < 1e15) {
    return std::to_string(static_cast<long long>(value));
  }
  char text[32];
  std::snprintf(text, sizeof text, "%.6g", value);
  return text;
}

namespace internal {

// Parses all of `text` as a finite double; false on anything else (nan, inf, "1x").
inline bool ParseFiniteReal(const std::string& text, double* value) {
  if (text.empty()) return false;
  char* end = nullptr;
  errno = 0;
  *value = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && errno != ERANGE && std::isfinite(*value);
}

}  // namespace internal

// The validator of a numeric flag. CLI11 prefixes its message with the flag's name:
// "--epochs: 0 is not an integer in 1..100000".
inline CLI::Validator IntegerIn(int64_t lo, int64_t hi) {
  const std::string range = std::to_string(lo) + ".." + std::to_string(hi);
  return CLI::Validator(
      [lo, hi, range](std::string& text) -> std::string {
        int64_t value = 0;
        const char* end = text.data() + text.size();
        const auto [ptr, error] = std::from_chars(text.data(), end, value);
        if (error != std::errc() || ptr != end || value < lo || value > hi) {
          return "'" + text + "' is not an integer in " + range;
        }
        return {};
      },
      range, "IntegerIn");
}

// A real number in [lo, hi]; `lo_excluded` / `hi_excluded` open either end (a rate is
// > 0, a beta < 1).
inline CLI::Validator RealIn(double lo, double hi, bool lo_excluded = false, bool hi_excluded = false) {
  const std::string range = (lo_excluded ? "greater than " : "at least ") + PlainNumber(lo) +
                            (hi_excluded ? " and less than " : " and at most ") + PlainNumber(hi);
  return CLI::Validator(
      [lo, hi, lo_excluded, hi_excluded, range](std::string& text) -> std::string {
        double value = 0;
        if (!internal::ParseFiniteReal(text, &value) || value > hi || value < lo || (lo_excluded && value == lo) ||
            (hi_excluded && value == hi)) {
          return "'" + text + "' is not a finite number " + range;
        }
        return {};
      },
      (lo_excluded ? "(" : "[") + PlainNumber(lo) + ", " + PlainNumber(hi) + (hi_excluded ? ")" : "]"), "RealIn");
}

// A number > 0 and at most `hi`.
inline CLI::Validator PositiveAtMost(double hi) { return RealIn(0.0, hi, /*lo_excluded=*/true); }

// --lr of every command: the one rule of core/train/learning_rate.h (1e-8..1).
inline CLI::Validator LearningRate() { return RealIn(train::kMinLearningRate, train::kMaxLearningRate); }

// A seed: an unsigned 64-bit integer, written in decimal digits only (no sign, no
// exponent), so -1, 2^64 and 1e23 are refused instead of silently wrapping.
inline CLI::Validator Seed() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        uint64_t value = 0;
        const char* end = text.data() + text.size();
        const auto [ptr, error] = std::from_chars(text.data(), end, value);
        if (text.empty() || text[0] == '-' || text[0] == '+' || error != std::errc() || ptr != end) {
          return "'" + text + "' is not a seed: an integer in 0..18446744073709551615";
        }
        return {};
      },
      "UINT64", "Seed");
}

// --threads for a compute command: 1..kMaxThreads (0 too, meaning "OpenMP's default",
// when `allow_default`).
inline CLI::Option* AddThreadsOption(CLI::App& app, int& threads, bool allow_default = false) {
  return app
      .add_option("--threads", threads, allow_default ? "Threads (0: OpenMP's default)" : "Threads")
      ->capture_default_str()
      ->check(IntegerIn(allow_default ? 0 : 1, kMaxThreads));
}

inline CLI::Option* AddSeedOption(CLI::App& app, uint64_t& seed, const std::string& description,
                                  const std::string& name = "--seed") {
  return app.add_option(name, seed, description)->capture_default_str()->check(Seed());
}

// JSON text for stdout. Names that are not UTF-8 (a file or channel name is any bytes)
// come out with U+FFFD in place of the bad bytes instead of throwing json type_error 316
// and losing the whole report.
inline std::string DumpJson(const nlohmann::json& value, int indent = 2) {
  return value.dump(indent, ' ', false, nlohmann::json::error_handler_t::replace);
}

// Physical memory of this machine, bytes.
inline double PhysicalMemoryBytes() {
  return static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGESIZE));
}

inline std::string GiB(double bytes) {
  char text[32];
  std::snprintf(text, sizeof text, "%.1f GiB", bytes / (1024.0 * 1024.0 * 1024.0));
  return text;
}

// Throws before anything is allocated when `bytes` (computed in double, so it cannot
// overflow) exceed the machine's memory: "`what` would need 37.3 GiB; this machine has
// 7.8 GiB".
inline void RequireMemory(double bytes, const std::string& what) {
  const double available = PhysicalMemoryBytes();
  if (!(bytes <= available)) {
    throw std::invalid_argument(what + " would need " + GiB(bytes) + " of memory; this machine has " +
                                GiB(available));
  }
}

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
// nothing already saved is lost; when its folder does not exist; and when it names one
// of `inputs`, whatever the flags.
inline void CheckOutputPath(const std::string& path, bool force, const std::vector<std::string>& inputs = {},
                            const std::string& flag = "--out") {
  CheckOutputIsNotAnInput(path, inputs, flag);
  std::filesystem::path folder = std::filesystem::path(path).parent_path();
  if (folder.empty()) folder = ".";
  std::error_code error;
  if (!std::filesystem::is_directory(folder, error)) {
    throw std::invalid_argument(flag + " " + path + ": folder " + folder.string() + " does not exist");
  }
  // A temporary file beside the target, removed at once: a folder that cannot take the
  // output, or a target that is no regular file (a device, a FIFO: --force never makes
  // those writable), fails now, not after the work.
  try {
    AtomicFile probe(path, Overwrite::kYes);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(flag + " " + path + ": " + e.what());
  }
  if (std::filesystem::exists(path) && !force) {
    throw std::invalid_argument(path + " exists; pass --force to overwrite it");
  }
}

}  // namespace nanotune::apps
