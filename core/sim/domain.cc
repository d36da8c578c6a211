#include "core/sim/domain.h"

#include <cmath>
#include <stdexcept>

namespace nanotune::sim {

Domain ParseDomain(const std::string& name) {
  if (name == "sim") return Domain::kSim;
  if (name == "field") return Domain::kField;
  if (name == "sim2real") return Domain::kSim2Real;
  throw std::invalid_argument("unknown domain '" + name + "' (expected 'sim', 'field' or 'sim2real')");
}

std::string DomainName(Domain domain) {
  switch (domain) {
    case Domain::kSim: return "sim";
    case Domain::kField: return "field";
    case Domain::kSim2Real: return "sim2real";
  }
  return "?";
}

Domain WorldDomain(Domain domain) { return domain == Domain::kSim2Real ? Domain::kField : domain; }

namespace {

// A parameter's name and where it lives in Sim2RealParams (ints are stored as double
// through the setter).
struct Field {
  const char* name;
  double Sim2RealParams::*real = nullptr;
  int Sim2RealParams::*integer = nullptr;
};

const std::vector<Field>& Fields() {
  using P = Sim2RealParams;
  static const std::vector<Field> fields = {
      {"focal_scale", &P::focal_scale},
      {"principal_dx_px", &P::principal_dx_px},
      {"principal_dy_px", &P::principal_dy_px},
      {"mount_pitch_rad", &P::mount_pitch_rad},
      {"mount_roll_rad", &P::mount_roll_rad},
      {"mount_pitch_per_flight_rad", &P::mount_pitch_per_flight_rad},
      {"k1", &P::k1},
      {"k2", &P::k2},
      {"corner_illumination", &P::corner_illumination},
      {"ae_target", &P::ae_target},
      {"ae_jitter", &P::ae_jitter},
      {"tone_gamma", &P::tone_gamma},
      {"black_level", &P::black_level},
      {"exposure_time_per_unit_s", &P::exposure_time_per_unit_s},
      {"exposure_time_max_s", &P::exposure_time_max_s},
      {"lens_blur_sigma_px", &P::lens_blur_sigma_px},
      {"read_noise_dn", &P::read_noise_dn},
      {"row_noise_dn", &P::row_noise_dn},
      {"flicker_depth", &P::flicker_depth},
      {"flicker_hz", &P::flicker_hz},
      {"banding_period_rows", &P::banding_period_rows},
      {"extra_clutter", nullptr, &P::extra_clutter},
      {"height_offset_m", &P::height_offset_m},
      {"clothing_contrast", &P::clothing_contrast},
      {"shirt_front_contrast", &P::shirt_front_contrast},
      {"flow_scale_error", &P::flow_scale_error},
      {"yaw_bias_rad_s", &P::yaw_bias_rad_s},
  };
  return fields;
}

}  // namespace

Sim2RealParams Sim2RealParams::Defaults() {
  // Sources and reasons: docs/simulator.md, "sim2real". Chosen on the development
  // flights (seeds 9001 to 9010), never on the preset's sim2real flights.
  Sim2RealParams p;
  p.focal_scale = 1.0;
  p.principal_dx_px = 2.0;
  p.principal_dy_px = -16.0;
  p.mount_pitch_rad = 0.12;
  p.mount_roll_rad = 0.02;
  p.mount_pitch_per_flight_rad = 0.015;
  p.k1 = -0.08;
  p.k2 = 0.01;
  p.corner_illumination = 0.35;
  p.ae_target = 0.18;
  p.ae_jitter = 0.08;
  p.tone_gamma = 1.0;
  p.black_level = 0.03;
  p.exposure_time_per_unit_s = 0.01;
  p.exposure_time_max_s = 0.033;
  p.lens_blur_sigma_px = 0.7;
  p.read_noise_dn = 2.5;
  p.row_noise_dn = 1.5;
  p.flicker_depth = 0.15;
  p.flicker_hz = 100.0;
  p.banding_period_rows = 50.0;
  p.extra_clutter = 24;
  p.height_offset_m = 0.0;
  p.clothing_contrast = 0.3;
  p.shirt_front_contrast = 0.0;
  p.flow_scale_error = 0.03;
  p.yaw_bias_rad_s = 0.0005;
  return p;
}

std::vector<std::string> Sim2RealParams::Causes() {
  return {"intrinsics", "tilt",  "distortion", "vignetting", "exposure", "blur",
          "noise",      "banding", "clutter",  "people",     "drift"};
}

Sim2RealParams Sim2RealParams::Without(const std::string& cause) const {
  const Sim2RealParams field;  // the members' defaults are the field camera's values
  Sim2RealParams p = *this;
  if (cause == "intrinsics") {
    p.focal_scale = field.focal_scale;
    p.principal_dx_px = field.principal_dx_px;
    p.principal_dy_px = field.principal_dy_px;
  } else if (cause == "tilt") {
    p.mount_pitch_rad = field.mount_pitch_rad;
    p.mount_roll_rad = field.mount_roll_rad;
    p.mount_pitch_per_flight_rad = field.mount_pitch_per_flight_rad;
  } else if (cause == "distortion") {
    p.k1 = field.k1;
    p.k2 = field.k2;
  } else if (cause == "vignetting") {
    p.corner_illumination = field.corner_illumination;
  } else if (cause == "exposure") {
    p.ae_target = field.ae_target;
    p.ae_jitter = field.ae_jitter;
    p.tone_gamma = field.tone_gamma;
    p.black_level = field.black_level;
  } else if (cause == "blur") {
    p.exposure_time_per_unit_s = field.exposure_time_per_unit_s;
    p.exposure_time_max_s = field.exposure_time_max_s;
    p.lens_blur_sigma_px = field.lens_blur_sigma_px;
  } else if (cause == "noise") {
    p.read_noise_dn = field.read_noise_dn;
    p.row_noise_dn = field.row_noise_dn;
  } else if (cause == "banding") {
    p.flicker_depth = field.flicker_depth;
  } else if (cause == "clutter") {
    p.extra_clutter = field.extra_clutter;
  } else if (cause == "people") {
    p.height_offset_m = field.height_offset_m;
    p.clothing_contrast = field.clothing_contrast;
    p.shirt_front_contrast = field.shirt_front_contrast;
  } else if (cause == "drift") {
    p.flow_scale_error = field.flow_scale_error;
    p.yaw_bias_rad_s = field.yaw_bias_rad_s;
  } else {
    std::string known;
    for (const std::string& name : Causes()) known += (known.empty() ? "" : ", ") + name;
    throw std::invalid_argument("unknown sim2real cause '" + cause + "' (expected one of " + known + ")");
  }
  return p;
}

void Sim2RealParams::Set(const std::string& name, double value) {
  if (!std::isfinite(value)) throw std::invalid_argument("sim2real parameter " + name + " must be finite");
  for (const Field& field : Fields()) {
    if (name != field.name) continue;
    if (field.real != nullptr) {
      this->*field.real = value;
    } else {
      if (value != static_cast<int>(value)) {
        throw std::invalid_argument("sim2real parameter " + name + " takes a whole number, got " + std::to_string(value));
      }
      this->*field.integer = static_cast<int>(value);
    }
    return;
  }
  throw std::invalid_argument("unknown sim2real parameter '" + name + "'");
}

void Sim2RealParams::Validate() const {
  auto require = [](bool ok, const char* name, double value, const char* range) {
    if (!ok || !std::isfinite(value)) {
      throw std::invalid_argument(std::string("sim2real parameter ") + name + " = " + std::to_string(value) +
                                  " is outside " + range);
    }
  };
  require(focal_scale > 0.0, "focal_scale", focal_scale, "(0, inf)");
  require(std::abs(mount_pitch_rad) <= 0.5, "mount_pitch_rad", mount_pitch_rad, "[-0.5, 0.5]");
  require(std::abs(mount_roll_rad) <= 0.5, "mount_roll_rad", mount_roll_rad, "[-0.5, 0.5]");
  require(mount_pitch_per_flight_rad >= 0.0 && mount_pitch_per_flight_rad <= 0.5, "mount_pitch_per_flight_rad",
          mount_pitch_per_flight_rad, "[0, 0.5]");
  require(corner_illumination >= 0.0 && corner_illumination <= 1.0, "corner_illumination", corner_illumination, "[0, 1]");
  require(ae_target > 0.0 && ae_target < 1.0, "ae_target", ae_target, "(0, 1)");
  require(ae_jitter >= 0.0, "ae_jitter", ae_jitter, "[0, inf)");
  require(tone_gamma > 0.0, "tone_gamma", tone_gamma, "(0, inf)");
  require(black_level >= 0.0 && black_level < 1.0, "black_level", black_level, "[0, 1)");
  require(exposure_time_per_unit_s > 0.0, "exposure_time_per_unit_s", exposure_time_per_unit_s, "(0, inf)");
  require(exposure_time_max_s > 0.0, "exposure_time_max_s", exposure_time_max_s, "(0, inf)");
  require(lens_blur_sigma_px >= 0.0, "lens_blur_sigma_px", lens_blur_sigma_px, "[0, inf)");
  require(read_noise_dn >= 0.0, "read_noise_dn", read_noise_dn, "[0, inf)");
  require(row_noise_dn >= 0.0, "row_noise_dn", row_noise_dn, "[0, inf)");
  require(flicker_depth >= 0.0 && flicker_depth <= 1.0, "flicker_depth", flicker_depth, "[0, 1]");
  require(flicker_hz > 0.0, "flicker_hz", flicker_hz, "(0, inf)");
  require(banding_period_rows > 0.0, "banding_period_rows", banding_period_rows, "(0, inf)");
  require(extra_clutter >= 0 && extra_clutter <= 1000, "extra_clutter", extra_clutter, "[0, 1000]");
  require(std::abs(height_offset_m) <= 0.5, "height_offset_m", height_offset_m, "[-0.5, 0.5]");
  require(clothing_contrast >= 0.0 && clothing_contrast <= 2.0, "clothing_contrast", clothing_contrast, "[0, 2]");
  require(shirt_front_contrast >= 0.0 && shirt_front_contrast <= 1.0, "shirt_front_contrast", shirt_front_contrast,
          "[0, 1]");
  require(std::abs(flow_scale_error) < 1.0, "flow_scale_error", flow_scale_error, "(-1, 1)");
  require(std::abs(yaw_bias_rad_s) <= 1.0, "yaw_bias_rad_s", yaw_bias_rad_s, "[-1, 1]");
}

std::vector<std::pair<std::string, double>> Sim2RealParams::Values() const {
  std::vector<std::pair<std::string, double>> values;
  for (const Field& field : Fields()) {
    values.emplace_back(field.name, field.real != nullptr ? this->*field.real : this->*field.integer);
  }
  return values;
}

}  // namespace nanotune::sim
