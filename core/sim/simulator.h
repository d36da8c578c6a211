#pragma once
// Simulated flights: a room, a subject who moves, a drone that follows, the
// camera's frames, exact ground truth and noisy odometry, as a data::Flight.
// Every random choice derives from FlightSpec::seed (and room_seed), and the
// frames do not depend on the number of threads used to render them.

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/data/flight.h"
#include "core/sim/camera.h"
#include "core/sim/domain.h"
#include "core/sim/odometry.h"

namespace nanotune::sim {

struct FlightSpec {
  Domain domain = Domain::kSim;
  int subject = 0;  // 0: a random person drawn from the seed; 1..3: the field subjects
  double duration_s = 60.0;
  double rate_hz = 4.0;
  uint64_t seed = 1;
  std::optional<uint64_t> room_seed;  // default: derived from `seed`
  int64_t start_utime = 1'700'000'000'000'000;  // 2023-11-14, microseconds since the epoch
  OdometryNoise odometry;
  PinholeCamera camera;  // 160x96; the field of view may be changed for experiments
  // For studying the domain shift one factor at a time: the room or the sensor of
  // another domain (default: the flight's own).
  std::optional<Domain> room_domain;
  std::optional<Domain> sensor_domain;
  // The sim-to-real causes of a `sim2real` flight (unused in the other domains):
  // the lens, the mounting tilt, the camera's faults, clutter, people, odometry drift.
  Sim2RealParams sim2real = Sim2RealParams::Defaults();
  // The paper's cooperative scenario: for the first hold_s of the flight the subject
  // stands facing the drone, which hovers kHoldDistance ahead at head height, and the
  // flight carries the operator's statement of that pose, kStatedHoldPose
  // (data::SubjectHold). The statement is as good as the drone's controller: what the
  // subject really holds differs by its position and yaw errors. 0: no hold.
  double hold_s = 0.0;
  int threads = 0;  // OpenMP threads for rendering; 0 = OpenMP's default
  std::string name;  // default: made from domain, subject and seed
};

inline constexpr double kHoldDistance = 1.5;  // m, Frontnet's following distance
// "Facing the drone, 1.5 m ahead, at the camera's height".
inline constexpr geometry::Pose4d kStatedHoldPose{kHoldDistance, 0.0, 0.0, 0.0};

// Called now and then with the frames rendered so far and the total.
using ProgressCallback = std::function<void(size_t done, size_t total)>;

// The holds a flight of `spec` states (none when hold_s is 0): its frames start at
// spec.start_utime.
std::vector<data::SubjectHold> StatedHolds(const FlightSpec& spec);

// Throws std::invalid_argument for a non-positive duration or rate, a rate above
// 100 Hz, a subject outside 0..3, a hold outside [0, duration], a camera that is not 160x96 with a field of
// view in (0, pi), or (sim2real) a cause's parameter outside its range.
data::Flight SimulateFlight(const FlightSpec& spec, const ProgressCallback& progress = {});

// Several flights one after the other in one Flight (10 s gaps between them),
// e.g. many rooms and people for pretraining. Each segment keeps its own
// start_utime offset from the first.
data::Flight SimulateSegments(const std::vector<FlightSpec>& segments, const std::string& name,
                              const ProgressCallback& progress = {});

// One output file of a preset.
struct PresetFile {
  std::string file_name;  // e.g. "sim_train.lcmlog"
  std::vector<FlightSpec> segments;
};

// The paper-sized benchmark: sim_train (50 rooms and people, 20,000 frames),
// sim_val (5 more, 2,000 frames), field_subject{1,2,3} (400 s at 4 Hz each, one
// field room, as the real test set was recorded in one arena) and
// sim2real_subject{1,2,3} (the same subjects, 400 s at 4 Hz, in one sim2real room).
std::vector<PresetFile> PaperPreset(uint64_t seed = 2024);

// A larger pretraining set: sim_train with `segments` rooms and people (40 s at 5 Hz,
// 200 frames each; 300 segments make 60,000 frames) and sim_val with 10 more (2,000
// frames), all from seeds other than the paper preset's.
std::vector<PresetFile> PretrainPreset(uint64_t seed = 2024, int segments = 300);

// Simulates the segments of `file` one after the other and streams their frames into
// a flight log at `path`, so a preset never holds more than one segment's frames; the
// log appears only when complete (data::FlightLogWriter). `adjust` is applied to each
// segment's spec first (threads, odometry noise); `progress` gets (frames done, frames
// in the file). Returns the samples without their images, for a summary. Throws like
// FlightLogWriter when `path` exists.
data::Flight WritePresetFile(const PresetFile& file, const std::string& path,
                             const std::function<void(FlightSpec&)>& adjust = {},
                             const ProgressCallback& progress = {});

}  // namespace nanotune::sim
