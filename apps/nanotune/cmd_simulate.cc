// `nanotune simulate ...`: simulated flights as LCM logs (docs/simulator.md), and
// `nanotune bench simulate`: how fast the world renders.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <omp.h>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/flight_info.h"
#include "core/data/flight_log.h"
#include "core/sim/preset_ranks.h"
#include "core/sim/simulator.h"
#include "core/util/mpi_world.h"

namespace nanotune::apps {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Progress on the terminal: a line rewritten in place on a TTY, else a line per
// 25% so that logs stay short.
class Progress {
 public:
  explicit Progress(std::string what) : what_(std::move(what)), tty_(isatty(STDERR_FILENO)), start_(Clock::now()) {}

  void Update(size_t done, size_t total) {
    const int quarter = total > 0 ? static_cast<int>(4 * done / total) : 4;
    if (!tty_ && quarter == last_quarter_) return;
    last_quarter_ = quarter;
    const double seconds = SecondsSince(start_);
    std::fprintf(stderr, "%s%s: %zu/%zu frames (%.0f frames/s)%s", tty_ ? "\r" : "", what_.c_str(), done, total,
                 seconds > 0 ? done / seconds : 0.0, tty_ ? "" : "\n");
    if (tty_ && done == total) std::fprintf(stderr, "\n");
  }

 private:
  std::string what_;
  bool tty_;
  Clock::time_point start_;
  int last_quarter_ = -1;
};

void RefuseExisting(const fs::path& path) {
  if (fs::exists(path)) {
    throw std::runtime_error("'" + path.string() + "' already exists; not overwriting it");
  }
}

void PrintSummary(const std::string& path, const data::Flight& flight) {
  const data::FlightInfo info = data::SummarizeFlight(flight);
  std::printf("%s: %lld frames, %.1f s", path.c_str(), static_cast<long long>(info.frames), info.duration_s);
  if (info.label_ranges) {
    const data::LabelRanges& r = *info.label_ranges;
    std::printf(", labels x [%.2f, %.2f] y [%.2f, %.2f] z [%.2f, %.2f] phi [%.2f, %.2f]", r.x.min, r.x.max, r.y.min,
                r.y.max, r.z.min, r.z.max, r.phi.min, r.phi.max);
  }
  std::printf(", %zu still intervals (%.1f s)\n", info.still_intervals.size(), info.still_duration_s);
}

struct SimulateOptions {
  std::string domain = "sim";
  int subject = 0;
  double duration_s = 60.0;
  double rate_hz = 4.0;
  uint64_t seed = 1;
  std::optional<uint64_t> room_seed;
  std::string preset;
  std::string out;
  int threads = 0;
  bool perfect_odometry = false;
  double hold_s = 0.0;
  int segments = 300;
  sim::OdometryNoise odometry;
  std::string only;                       // --preset: only the files whose names start so
  std::vector<std::string> sim2real_off;  // causes switched off
  std::vector<std::string> sim2real_set;  // NAME=VALUE
};

// The sim2real causes after --sim2real-off and --sim2real-set (and --perfect-odometry,
// which also takes the drift away).
sim::Sim2RealParams Sim2RealCauses(const SimulateOptions& options) {
  sim::Sim2RealParams causes = sim::Sim2RealParams::Defaults();
  for (const std::string& cause : options.sim2real_off) causes = causes.Without(cause);
  for (const std::string& assignment : options.sim2real_set) {
    const size_t equals = assignment.find('=');
    if (equals == std::string::npos) {
      throw std::invalid_argument("--sim2real-set takes NAME=VALUE, got '" + assignment + "'");
    }
    const std::string value = assignment.substr(equals + 1);
    size_t used = 0;
    double number = 0.0;
    try {
      number = std::stod(value, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != value.size()) {
      throw std::invalid_argument("--sim2real-set " + assignment + ": '" + value + "' is not a number");
    }
    causes.Set(assignment.substr(0, equals), number);
  }
  if (options.perfect_odometry) causes = causes.Without("drift");
  causes.Validate();  // before any file of a preset is written
  return causes;
}

int RunPreset(const SimulateOptions& options, const MpiWorld* world) {
  if (options.preset != "paper" && options.preset != "pretrain") {
    throw std::invalid_argument("unknown preset '" + options.preset + "' (expected 'paper' or 'pretrain')");
  }
  const fs::path dir(options.out);
  std::vector<sim::PresetFile> files =
      options.preset == "paper" ? sim::PaperPreset(options.seed) : sim::PretrainPreset(options.seed, options.segments);
  if (!options.only.empty()) {
    std::erase_if(files, [&](const sim::PresetFile& file) { return file.file_name.rfind(options.only, 0) != 0; });
    if (files.empty()) throw std::invalid_argument("--only " + options.only + ": no file of the preset starts so");
  }
  const sim::Sim2RealParams causes = Sim2RealCauses(options);
  const bool root = world == nullptr || world->rank() == 0;
  if (root) {
    for (const sim::PresetFile& file : files) RefuseExisting(dir / file.file_name);
    fs::create_directories(dir);
  }
  for (const sim::PresetFile& file : files) {
    const std::string path = (dir / file.file_name).string();
    Progress progress(file.file_name);
    const data::Flight all = sim::WritePresetFileOverRanks(
        file, path, world,
        [&](sim::FlightSpec& spec) {
          spec.threads = options.threads;
          spec.odometry = options.perfect_odometry ? sim::OdometryNoise::Perfect() : options.odometry;
          spec.sim2real = causes;
          spec.hold_s = options.hold_s;
        },
        [&](size_t done, size_t total) { progress.Update(done, total); });
    if (root) PrintSummary(path, all);
  }
  return 0;
}

// Under mpirun the rooms are rendered over the ranks and rank 0 alone writes, the same
// files (core/sim/preset_ranks.h); a rank that fails ends them all rather than leave
// the others waiting for it.
int RunPresetOnRanks(const SimulateOptions& options) {
  const std::shared_ptr<MpiWorld> world = MpiWorld::OpenIfLaunched();
  if (world == nullptr || world->size() == 1) return RunPreset(options, world.get());
  try {
    return RunPreset(options, world.get());
  } catch (const std::exception& error) {
    std::fprintf(stderr, "error (rank %d): %s\n", world->rank(), error.what());
    world->Abort(1);
  }
}

int RunSimulate(const SimulateOptions& options) {
  if (options.out.empty()) throw std::invalid_argument("--out is required");
  if (!options.preset.empty()) return RunPresetOnRanks(options);
  RefuseExisting(options.out);
  CheckOutputPath(options.out, /*force=*/false);  // a missing folder fails now, not after rendering
  // Frames are kept in memory until the log is written: refuse what cannot fit before
  // rendering anything (computed in double: rate x duration cannot overflow).
  const double frames = std::floor(options.duration_s * options.rate_hz) + 1.0;
  RequireMemory(frames * (data::kFrameWidth * data::kFrameHeight + 512.0),
                "simulate --duration " + PlainNumber(options.duration_s) + " --rate " + PlainNumber(options.rate_hz) +
                    " (" + PlainNumber(frames) + " frames)");
  sim::FlightSpec spec;
  spec.domain = sim::ParseDomain(options.domain);
  spec.subject = options.subject;
  spec.duration_s = options.duration_s;
  spec.rate_hz = options.rate_hz;
  spec.seed = options.seed;
  spec.room_seed = options.room_seed;
  spec.threads = options.threads;
  spec.odometry = options.perfect_odometry ? sim::OdometryNoise::Perfect() : options.odometry;
  spec.sim2real = Sim2RealCauses(options);
  spec.hold_s = options.hold_s;
  Progress progress(fs::path(options.out).filename().string());
  const data::Flight flight = sim::SimulateFlight(spec, [&](size_t done, size_t total) { progress.Update(done, total); });
  data::WriteFlightLog(flight, options.out);
  PrintSummary(options.out, flight);
  return 0;
}

CommandRunner SetupSimulate(CLI::App& app) {
  auto options = std::make_shared<SimulateOptions>();
  app.add_option("--domain", options->domain,
                 "sim (clean pretraining world), field (deployment world) or sim2real (the field world through the "
                 "real camera and odometry, docs/simulator.md)")
      ->capture_default_str();
  app.add_option("--subject", options->subject, "0: a random person; 1..3: the field subjects")->capture_default_str()
      ->check(IntegerIn(0, 3));
  app.add_option("--duration", options->duration_s, "flight duration, s")->capture_default_str()
      ->check(PositiveAtMost(1e9));
  app.add_option("--rate", options->rate_hz, "frame rate, Hz")->capture_default_str()->check(PositiveAtMost(100));
  AddSeedOption(app, options->seed, "seed of every random choice (the preset's too)");
  app.add_option_function<uint64_t>(
         "--room-seed", [options](const uint64_t& seed) { options->room_seed = seed; },
         "seed of the room (default: derived from --seed)")
      ->check(Seed());
  app.add_option("--preset", options->preset,
                 "'paper': write the whole benchmark into the --out directory; 'pretrain': a larger sim_train and "
                 "sim_val");
  app.add_option("--segments", options->segments, "--preset pretrain: rooms and people in sim_train (200 frames each)")
      ->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--only", options->only,
                 "--preset: write only the files whose names start with this (e.g. sim2real, into an older preset "
                 "folder)");
  app.add_option("--sim2real-off", options->sim2real_off,
                 "sim2real: switch causes off (intrinsics, tilt, distortion, vignetting, exposure, blur, noise, "
                 "banding, clutter, people, drift), comma-separated")
      ->delimiter(',');
  app.add_option("--sim2real-set", options->sim2real_set,
                 "sim2real: set parameters, NAME=VALUE (the members of sim::Sim2RealParams), comma-separated")
      ->delimiter(',');
  app.add_option("--out", options->out, "output .lcmlog file (a directory with --preset)")->required();
  AddThreadsOption(app, options->threads, /*allow_default=*/true);
  app.add_flag("--perfect-odometry", options->perfect_odometry, "odometry equal to the drone's true pose");
  app.add_option("--hold", options->hold_s,
                 "the paper's cooperative scenario: for the first SECONDS the subject stands facing the drone, 1.5 m "
                 "ahead at camera height, and the log states that pose (NANOTUNE_HOLD) as the operator would; the "
                 "t32 label setups then take their labels from it (0: no hold)")
      ->capture_default_str()->check(RealIn(0, 1e9));
  app.add_option("--odometry-xy-walk", options->odometry.xy_random_walk, "x, y random walk, m/sqrt(s)")
      ->capture_default_str()->check(RealIn(0, 10));
  app.add_option("--odometry-yaw-walk", options->odometry.yaw_random_walk, "yaw random walk, rad/sqrt(s)")
      ->capture_default_str()->check(RealIn(0, 10));
  app.add_option("--odometry-z-sigma", options->odometry.z_sigma_base, "z noise at zero range, m")
      ->capture_default_str()->check(RealIn(0, 10));
  app.add_option("--odometry-z-sigma-4m", options->odometry.z_sigma_at_4m, "z noise added at 4 m range (grows as z^8), m")
      ->capture_default_str()->check(RealIn(0, 10));
  return [options] { return RunSimulate(*options); };
}

NANOTUNE_REGISTER_COMMAND("simulate", "Simulate flights (a room, a person, the drone's camera) as LCM logs",
                          SetupSimulate);

CommandRunner SetupBenchSimulate(CLI::App& app) {
  auto frames = std::make_shared<int>(2000);
  auto threads = std::make_shared<int>(0);
  app.add_option("--frames", *frames, "frames per domain")->capture_default_str()->check(IntegerIn(1, 10000000));
  AddThreadsOption(app, *threads, /*allow_default=*/true);
  return [frames, threads] {
    RequireMemory(*frames * (data::kFrameWidth * data::kFrameHeight + 512.0),
                  "bench simulate --frames " + std::to_string(*frames));
    nlohmann::json result = {{"benchmark", "simulate"},
                             {"threads", *threads > 0 ? *threads : omp_get_max_threads()},
                             {"frames_per_domain", *frames}};
    double total_seconds = 0.0;
    for (sim::Domain domain : {sim::Domain::kSim, sim::Domain::kField}) {
      sim::FlightSpec spec;
      spec.domain = domain;
      spec.subject = domain == sim::Domain::kField ? 1 : 0;
      spec.rate_hz = 10.0;
      spec.duration_s = *frames / spec.rate_hz;
      spec.seed = 7;
      spec.threads = *threads;
      const Clock::time_point start = Clock::now();
      const data::Flight flight = sim::SimulateFlight(spec);
      const double seconds = SecondsSince(start);
      total_seconds += seconds;
      result[sim::DomainName(domain) + "_frames_per_s"] = flight.samples.size() / seconds;
    }
    result["seconds"] = total_seconds;
    result["frames_per_s"] = 2.0 * *frames / total_seconds;
    std::printf("%s\n", DumpJson(result, -1).c_str());
    return 0;
  };
}

NANOTUNE_REGISTER_BENCH("simulate", "Simulated frames per second (motion, rendering, camera model; both domains)",
                        SetupBenchSimulate);

}  // namespace
}  // namespace nanotune::apps
