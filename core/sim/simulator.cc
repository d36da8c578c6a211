#include "core/sim/simulator.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <omp.h>

#include "core/data/flight_log.h"
#include "core/sim/camera.h"
#include "core/sim/motion.h"
#include "core/sim/person.h"
#include "core/sim/random.h"
#include "core/sim/renderer.h"
#include "core/sim/room.h"
#include "core/sim/sensor.h"

namespace nanotune::sim {

namespace {

// The one field camera: its fixed-pattern noise is the same in every field flight.
constexpr uint64_t kFieldCameraSeed = 0x4d01b0;
// The sim2real drone's camera, another HM01B0 with its own fixed pattern.
constexpr uint64_t kSim2RealCameraSeed = 0x4d01b1;
constexpr double kStepS = 0.01;      // motion simulation step
constexpr double kWarmUpS = 3.0;     // the drone settles in front of the subject first
constexpr double kHoldSettleS = 3.0;  // more of it before a hold
constexpr size_t kChunkFrames = 256;  // frames rendered between auto-exposure passes

struct FrameState {
  BodyPose body;
  DroneState drone;
};

// How the camera sits on the drone: the lens (a sim2real frame is rendered wider
// through a pinhole and warped by it) and the mounting tilt.
struct Mount {
  std::optional<LensWarp> lens;
  double pitch = 0.0;
  double roll = 0.0;
};

Mount Sim2RealMount(const FlightSpec& spec) {
  const Sim2RealParams& causes = spec.sim2real;
  Mount mount;
  mount.lens.emplace(spec.camera, LensModel{causes.focal_scale, causes.principal_dx_px, causes.principal_dy_px,
                                            causes.k1, causes.k2});
  Rng mount_rng(DeriveSeed(spec.seed, "mount"));
  mount.pitch = causes.mount_pitch_rad + causes.mount_pitch_per_flight_rad * mount_rng.Normal();
  mount.roll = causes.mount_roll_rad;
  return mount;
}

std::string DefaultName(const FlightSpec& spec) {
  return DomainName(spec.domain) + (spec.subject > 0 ? "_subject" + std::to_string(spec.subject) : "") + "_seed" +
         std::to_string(spec.seed);
}

}  // namespace

std::vector<data::SubjectHold> StatedHolds(const FlightSpec& spec) {
  if (!(spec.hold_s > 0)) return {};
  return {{spec.start_utime, spec.start_utime + std::llround(spec.hold_s * 1e6), kStatedHoldPose}};
}

data::Flight SimulateFlight(const FlightSpec& spec, const ProgressCallback& progress) {
  if (!(spec.duration_s > 0.0)) throw std::invalid_argument("duration must be positive, got " + std::to_string(spec.duration_s));
  if (!(spec.rate_hz > 0.0) || spec.rate_hz > 100.0) {
    throw std::invalid_argument("rate must be in (0, 100] Hz, got " + std::to_string(spec.rate_hz));
  }
  if (!(spec.hold_s >= 0.0 && spec.hold_s <= spec.duration_s)) {
    throw std::invalid_argument("the hold must be 0 to the flight's " + std::to_string(spec.duration_s) +
                                " s, got " + std::to_string(spec.hold_s) + " s");
  }
  if (spec.subject < 0 || spec.subject > 3) {
    throw std::invalid_argument("subject must be 0 (random) or 1..3, got " + std::to_string(spec.subject));
  }
  if (spec.camera.width != data::kFrameWidth || spec.camera.height != data::kFrameHeight ||
      !(spec.camera.horizontal_fov_rad > 0.0 && spec.camera.horizontal_fov_rad < M_PI)) {
    throw std::invalid_argument("the camera must be " + std::to_string(data::kFrameWidth) + "x" +
                                std::to_string(data::kFrameHeight) + " with a field of view in (0, pi), got " +
                                std::to_string(spec.camera.width) + "x" + std::to_string(spec.camera.height) + ", " +
                                std::to_string(spec.camera.horizontal_fov_rad) + " rad");
  }
  const bool sim2real = spec.domain == Domain::kSim2Real;
  const Sim2RealParams& causes = spec.sim2real;
  if (sim2real) causes.Validate();
  const uint64_t room_seed = spec.room_seed ? *spec.room_seed : DeriveSeed(spec.seed, "room");
  Room room = MakeRoom(WorldDomain(spec.room_domain.value_or(spec.domain)), room_seed);
  // Drawn from the room's seed: the same room keeps the same clutter for every subject.
  if (sim2real && causes.extra_clutter > 0) AddClutter(&room, causes.extra_clutter, DeriveSeed(room_seed, "clutter"));
  Rng subject_rng(DeriveSeed(spec.seed, "subject"));
  Appearance appearance =
      spec.subject > 0 ? FieldSubjectAppearance(spec.subject) : RandomAppearance(WorldDomain(spec.domain), subject_rng);
  if (sim2real) {
    appearance.height_m += static_cast<float>(causes.height_offset_m);
    ScaleClothingContrast(&appearance, causes.clothing_contrast);
    ScaleShirtFrontContrast(&appearance, causes.shirt_front_contrast);
  }
  const MotionStyle style = spec.subject > 0 ? FieldSubjectStyle(spec.subject) : RandomMotionStyle(subject_rng);

  // 1. Motion, sequentially at 100 Hz (cheap), sampled at the frame times.
  SubjectMotion subject(style, room.subject_min.cast<double>(), room.subject_max.cast<double>(),
                        DeriveSeed(spec.seed, "subject_motion"));
  DroneFollower drone(room.drone_min.cast<double>(), room.drone_max.cast<double>(),
                      HeadCenter(appearance, subject.pose()), subject.pose().facing, DeriveSeed(spec.seed, "drone"));
  const size_t frames = static_cast<size_t>(std::max(1L, std::lround(spec.duration_s * spec.rate_hz)));
  const double frame_period = 1.0 / spec.rate_hz;
  const int steps_per_frame = std::max(1, static_cast<int>(std::ceil(frame_period / kStepS - 1e-9)));
  const double dt = frame_period / steps_per_frame;
  auto step = [&] {
    subject.Step(dt);
    drone.Step(dt, HeadCenter(appearance, subject.pose()), subject.pose().facing);
  };
  // A hold starts before the warm-up, which it lengthens so that the drone has
  // climbed or sunk to the head's height when frames start (the position controller
  // settles in about 4 s).
  const double warm_up_s = spec.hold_s > 0 ? kWarmUpS + kHoldSettleS : kWarmUpS;
  if (spec.hold_s > 0) {
    subject.HoldFacing(warm_up_s + spec.hold_s, drone.state().position.head<2>());
    const Eigen::Vector3d head = HeadCenter(appearance, subject.pose());
    drone.HoldInFront(warm_up_s + spec.hold_s, kHoldDistance, head.z(), head);
  }
  for (int i = 0, n = static_cast<int>(std::ceil(warm_up_s / dt)); i < n; ++i) step();
  std::vector<FrameState> states(frames);
  for (size_t k = 0; k < frames; ++k) {
    states[k] = {subject.pose(), drone.state()};
    for (int i = 0; i < steps_per_frame; ++i) step();
  }

  // 2. Frames: render in parallel, auto-expose sequentially, expose in parallel.
  const Mount mount = sim2real ? Sim2RealMount(spec) : Mount{};
  const std::optional<LensWarp>& lens = mount.lens;
  const double mount_pitch = mount.pitch, mount_roll = mount.roll;
  const Renderer renderer(lens ? lens->render_camera() : spec.camera);
  const Domain sensor_domain = spec.sensor_domain.value_or(spec.domain);
  const SensorModel model =
      sensor_domain == Domain::kSim2Real ? Sim2RealSensorModel(causes) : SensorModelFor(sensor_domain);
  const Sensor sensor(model, cv::Size(spec.camera.width, spec.camera.height),
                      sensor_domain == Domain::kSim2Real ? kSim2RealCameraSeed : kFieldCameraSeed);
  const float focal = static_cast<float>(renderer.camera().focal_px());
  const int threads = spec.threads > 0 ? spec.threads : omp_get_max_threads();
  Rng exposure_rng(DeriveSeed(spec.seed, "exposure"));
  float exposure = model.fixed_exposure;
  float last_metered = 0.0f;

  data::Flight flight;
  flight.name = spec.name.empty() ? DefaultName(spec) : spec.name;
  flight.samples.resize(frames);
  std::vector<cv::Mat> radiance(std::min(frames, kChunkFrames));
  std::vector<float> metered(radiance.size());
  std::vector<float> exposures(radiance.size());
  for (size_t chunk = 0; chunk < frames; chunk += kChunkFrames) {
    const int count = static_cast<int>(std::min(kChunkFrames, frames - chunk));
#pragma omp parallel for schedule(dynamic, 4) num_threads(threads)
    for (int i = 0; i < count; ++i) {
      const FrameState& state = states[chunk + i];
      const PersonGeometry person = PoseBody(appearance, state.body);
      CameraPose pose;
      pose.position = state.drone.position;
      pose.yaw = state.drone.yaw;
      pose.pitch = state.drone.pitch + mount_pitch;
      pose.roll = state.drone.roll + mount_roll;
      RenderBuffers buffers;
      renderer.Render(pose, room, &person, &buffers);
      if (lens) {
        lens->Apply(buffers.radiance, &radiance[i]);
      } else {
        radiance[i] = buffers.radiance;
      }
      metered[i] = MeterRadiance(radiance[i]);
    }
    for (int i = 0; i < count; ++i) {
      if (model.auto_exposure) {
        // The exposure of a frame is set from what the previous one metered.
        exposure = (chunk + i == 0) ? model.ae_target / std::max(metered[0], 1e-4f)
                                    : NextExposure(exposure, last_metered, model);
        exposure *= static_cast<float>(std::exp(model.ae_jitter * exposure_rng.Normal()));
        exposure = std::clamp(exposure, model.exposure_min, model.exposure_max);
      }
      exposures[i] = exposure;
      last_metered = metered[i];
    }
#pragma omp parallel for schedule(dynamic, 4) num_threads(threads)
    for (int i = 0; i < count; ++i) {
      const size_t k = chunk + i;
      const DroneState& d = states[k].drone;
      const double c = std::cos(d.yaw), s = std::sin(d.yaw);
      const double v_left = -s * d.velocity.x() + c * d.velocity.y();
      // Image motion: yaw sweeps the whole image; translation is taken at 2 m depth.
      const ImageMotion motion{focal * static_cast<float>(d.yaw_rate + v_left / 2.0),
                               focal * static_cast<float>(d.velocity.z() / 2.0)};
      data::Sample& sample = flight.samples[k];
      sensor.Expose(radiance[i], exposures[i], motion, DeriveSeed(spec.seed, "noise", k), &sample.image);
      sample.utime = spec.start_utime + std::llround(static_cast<double>(k) * frame_period * 1e6);
      const geometry::Pose4d drone_truth{d.position.x(), d.position.y(), d.position.z(), d.yaw};
      const Eigen::Vector3d head = HeadCenter(appearance, states[k].body);
      const geometry::Pose4d subject_truth{head.x(), head.y(), head.z(),
                                           geometry::WrapAngle(states[k].body.facing + M_PI)};
      sample.drone_truth = drone_truth;
      sample.subject_truth = subject_truth;
      sample.label = drone_truth.Between(subject_truth);
    }
    if (progress) progress(chunk + count, frames);
  }
  OdometryNoise odometry = spec.odometry;
  if (sim2real) {
    odometry.flow_scale_error += causes.flow_scale_error;
    odometry.yaw_bias_rad_s += causes.yaw_bias_rad_s;
  }
  ApplyOdometryNoise(&flight, odometry, DeriveSeed(spec.seed, "odometry"));
  flight.holds = StatedHolds(spec);
  return flight;
}

data::Flight SimulateSegments(const std::vector<FlightSpec>& segments, const std::string& name,
                              const ProgressCallback& progress) {
  size_t total = 0;
  for (const FlightSpec& spec : segments) total += static_cast<size_t>(std::max(1L, std::lround(spec.duration_s * spec.rate_hz)));
  data::Flight flight;
  flight.name = name;
  flight.samples.reserve(total);
  for (const FlightSpec& spec : segments) {
    const size_t before = flight.samples.size();
    data::Flight part = SimulateFlight(spec, [&](size_t done, size_t) {
      if (progress) progress(before + done, total);
    });
    if (!flight.samples.empty() && part.samples.front().utime <= flight.samples.back().utime) {
      throw std::invalid_argument("segment '" + part.name + "' starts before the previous one ends");
    }
    for (data::Sample& sample : part.samples) flight.samples.push_back(std::move(sample));
    flight.holds.insert(flight.holds.end(), part.holds.begin(), part.holds.end());
  }
  return flight;
}

namespace {

// `segments` sim flights of 40 s, one after the other with 10 s gaps.
PresetFile SimSegments(const std::string& file, uint64_t seed, const std::string& tag, int segments, double rate_hz) {
  PresetFile preset{file, {}};
  constexpr double kSegmentS = 40.0;
  for (int i = 0; i < segments; ++i) {
    FlightSpec spec;
    spec.domain = Domain::kSim;
    spec.duration_s = kSegmentS;
    spec.rate_hz = rate_hz;
    spec.seed = DeriveSeed(seed, tag, i);
    spec.start_utime += static_cast<int64_t>(i * (kSegmentS + 10.0) * 1e6);
    preset.segments.push_back(spec);
  }
  return preset;
}

}  // namespace

std::vector<PresetFile> PretrainPreset(uint64_t seed, int segments) {
  if (segments < 1) throw std::invalid_argument("the pretraining preset needs >= 1 segment, got " + std::to_string(segments));
  return {SimSegments("sim_train.lcmlog", seed, "pretrain_train", segments, 5.0),
          SimSegments("sim_val.lcmlog", seed, "pretrain_val", 10, 5.0)};
}

namespace {

// The preset's three 400 s flights of `domain`, one per field subject, in one room:
// TAG_subjectN.lcmlog, seeds derived from `seed` with the tags TAG and TAG_room.
void AppendSubjectFlights(Domain domain, const std::string& tag, uint64_t seed, std::vector<PresetFile>* files) {
  const uint64_t room = DeriveSeed(seed, tag + "_room");
  for (int subject = 1; subject <= 3; ++subject) {
    FlightSpec spec;
    spec.domain = domain;
    spec.subject = subject;
    spec.duration_s = 400.0;
    spec.rate_hz = 4.0;
    spec.seed = DeriveSeed(seed, tag, subject);
    spec.room_seed = room;
    spec.name = tag + "_subject" + std::to_string(subject);
    files->push_back({spec.name + ".lcmlog", {spec}});
  }
}

}  // namespace

std::vector<PresetFile> PaperPreset(uint64_t seed) {
  std::vector<PresetFile> files;
  files.push_back(SimSegments("sim_train.lcmlog", seed, "sim_train", 50, 10.0));
  files.push_back(SimSegments("sim_val.lcmlog", seed, "sim_val", 5, 10.0));
  AppendSubjectFlights(Domain::kField, "field", seed, &files);
  // Seeds of their own ("sim2real", "sim2real_room"): the field files keep their bits.
  AppendSubjectFlights(Domain::kSim2Real, "sim2real", seed, &files);
  return files;
}

data::Flight WritePresetFile(const PresetFile& file, const std::string& path,
                             const std::function<void(FlightSpec&)>& adjust, const ProgressCallback& progress) {
  size_t total = 0;
  for (const FlightSpec& spec : file.segments) total += static_cast<size_t>(std::lround(spec.duration_s * spec.rate_hz));
  data::FlightLogWriter writer(path);
  data::Flight all;
  all.name = file.file_name;
  for (FlightSpec spec : file.segments) {
    if (adjust) adjust(spec);
    const size_t before = all.samples.size();
    data::Flight flight = SimulateFlight(spec, [&](size_t done, size_t) {
      if (progress) progress(before + done, total);
    });
    for (const data::SubjectHold& hold : flight.holds) writer.AppendHold(hold);
    all.holds.insert(all.holds.end(), flight.holds.begin(), flight.holds.end());
    for (data::Sample& sample : flight.samples) {
      writer.Append(sample);
      sample.image.release();
      all.samples.push_back(std::move(sample));
    }
  }
  writer.Close();
  return all;
}

}  // namespace nanotune::sim
