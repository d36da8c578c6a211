#pragma once
// The domains of the simulated world: `sim`, the clean pretraining world (like
// a game-engine simulator); `field`, the deployment world (other rooms,
// lighting, clutter and people, and the real camera's imperfections); and
// `sim2real`, the field world seen through the real AI-deck camera and flown on
// the real Flow deck, with the documented sim-to-real causes of
// Sim2RealParams (docs/simulator.md, "sim2real").

#include <string>
#include <vector>

namespace nanotune::sim {

enum class Domain { kSim, kField, kSim2Real };

// "sim", "field" or "sim2real"; throws std::invalid_argument naming any other value.
Domain ParseDomain(const std::string& name);
std::string DomainName(Domain domain);

// The world (rooms, people, lights) a domain's flights take place in: sim2real
// flies in field rooms with field people; its differences are the camera's and
// the odometry's, plus extra clutter (Sim2RealParams).
Domain WorldDomain(Domain domain);

// The sim-to-real causes of the `sim2real` domain, each with its documented value
// (docs/simulator.md gives the source of each). A cause switched off
// (Sim2RealParams::Without) takes the `field` camera's value, so that switching all
// of them off leaves a `field` flight in a field room with more clutter.
struct Sim2RealParams {
  // Camera intrinsics: the lens's focal length against the nominal 80 px (90 deg),
  // and the principal point's offset from the image centre (lens decentre and the
  // onboard 96-row crop), pixels; +dy moves the image centre down.
  double focal_scale = 1.0;
  double principal_dx_px = 0.0;
  double principal_dy_px = 0.0;
  // Mounting tilt: the camera's pitch (> 0 nose down) and roll on the drone, and
  // a per-flight change of the pitch (the deck re-seated between flights), rad.
  double mount_pitch_rad = 0.0;
  double mount_roll_rad = 0.0;
  double mount_pitch_per_flight_rad = 0.0;
  // Lens distortion (Brown's radial model on normalised coordinates, as OpenCV):
  // r_distorted = r (1 + k1 r^2 + k2 r^4).
  double k1 = 0.0;
  double k2 = 0.0;
  // Vignetting: relative illumination at the image corners (field: 0.5).
  double corner_illumination = 0.5;
  // Auto-exposure and response: target mean linear level, per-frame log jitter, and
  // the output's tone curve, black + (1 - black) linear^(1 / gamma) (field: 0.25,
  // 0.05, gamma 1.8, black 0.05).
  double ae_target = 0.25;
  double ae_jitter = 0.05;
  double tone_gamma = 1.8;
  double black_level = 0.05;
  // Blur: exposure time per unit of exposure and its maximum, s, which set the motion
  // blur, and the lens's blur, Gaussian sigma in pixels (field: 10 ms, 30 ms, 0.7 px).
  double exposure_time_per_unit_s = 0.01;
  double exposure_time_max_s = 0.03;
  double lens_blur_sigma_px = 0.7;
  // HM01B0 noise (field: read 1.5 DN, row 0.8 DN) and rolling-shutter banding:
  // lamps flicker at `flicker_hz` with modulation depth `flicker_depth`; a row's
  // exposure integrates the flicker over the exposure time, so the bands'
  // amplitude is depth x |sinc(flicker_hz x exposure time)|, with `banding_period_rows`
  // rows per flicker period and a random phase per frame.
  double read_noise_dn = 1.5;
  double row_noise_dn = 0.8;
  double flicker_depth = 0.0;
  double flicker_hz = 100.0;
  double banding_period_rows = 50.0;
  // Clutter: pieces added to the field room (stands, monitors, stacked boxes, cables).
  int extra_clutter = 0;
  // People: the subject's height change (shoes, hair, posture) and a scale on the
  // clothes' contrast (real fabric is less saturated than a renderer's albedos).
  double height_offset_m = 0.0;
  double clothing_contrast = 1.0;
  // And how much of the top's front/back difference (ShirtFront) remains: 0 is a
  // plain top, the same front and back.
  double shirt_front_contrast = 1.0;
  // Odometry drift on top of FlightSpec::odometry's random walks: the optical
  // flow's scale error (relative, on the distance flown) and a gyro bias, rad/s.
  double flow_scale_error = 0.0;
  double yaw_bias_rad_s = 0.0;

  // The domain's documented values.
  static Sim2RealParams Defaults();
  // The names of the causes, in the docs' order: "intrinsics", "tilt",
  // "distortion", "vignetting", "exposure", "blur", "noise", "banding",
  // "clutter", "people", "drift".
  static std::vector<std::string> Causes();
  // These parameters with one cause switched off (its field value); throws
  // std::invalid_argument for an unknown cause.
  Sim2RealParams Without(const std::string& cause) const;
  // Sets one parameter by its name (the member's name); throws
  // std::invalid_argument for an unknown name or a value that is not finite.
  void Set(const std::string& name, double value);
  // Throws std::invalid_argument naming the first parameter outside its range (a
  // positive focal scale and flicker rate and period, illumination and depths in [0, 1],
  // noise, exposure times and clutter not negative, a tilt within +-0.5 rad).
  void Validate() const;
  // Every parameter as "name=value" pairs, in declaration order (for logs and docs).
  std::vector<std::pair<std::string, double>> Values() const;
};

}  // namespace nanotune::sim
