#pragma once
// A system-on-chip (plus the board it sits on) as data: what the cost model needs
// to turn MACs and bytes into seconds, joules and a memory placement. Chips are
// JSON files; GAP8 and GAP9 (gapmodel/chips/*.json) are built in.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace nanotune::gapmodel {

// Sustained MAC/cycle of the whole cluster for each pass kind. A chip file may give
// its own; otherwise the calibrated EfficiencyModel (time_model.h) supplies them.
struct MacRates {
  double forward = 0;
  double input_grad = 0;
  double weight_grad = 0;
};

struct Chip {
  std::string name;
  std::string description;
  int cluster_cores = 0;
  int fabric_controller_cores = 0;
  int fpus = 0;  // 0: floating point is emulated in software
  double cluster_clock_hz = 0;
  int64_t l1_bytes = 0;
  int64_t l2_bytes = 0;
  int64_t dram_bytes = 0;
  int64_t flash_bytes = 0;
  double power_watts = 0;
  // The drone around the chip: how long it flies and how much energy it carries.
  double flight_seconds = 0;
  double battery_joules = 0;
  std::optional<MacRates> mac_per_cycle;  // optional override of the calibrated model
  // Cluster MAC/cycle of integer kernels (int8 forward, int16-error backward), for the
  // integer trainer of quant/ (docs/gapmodel.md, "Integer kernels").
  std::optional<MacRates> int8_mac_per_cycle;

  bool has_fpu() const { return fpus > 0; }
};

// Parses a chip description. `source` names the file (or built-in) in error
// messages. Throws std::invalid_argument naming the source and the missing or bad
// field.
Chip ParseChip(const nlohmann::json& json, const std::string& source);
// Reads and parses a chip file; throws std::runtime_error if it cannot be read or
// is not JSON, std::invalid_argument if a field is missing or bad (naming the file).
Chip LoadChipFile(const std::string& path);
// The built-in chips ("gap8", "gap9"); throws std::invalid_argument for others.
Chip BuiltinChip(std::string_view name);
std::vector<std::string> BuiltinChipNames();

nlohmann::json ToJson(const Chip& chip);

// The chip running integer kernels: its int8_mac_per_cycle become its rates. Throws
// std::invalid_argument naming the chip when its description has no int8 figures.
Chip WithInt8Kernels(const Chip& chip);

}  // namespace nanotune::gapmodel
