#pragma once
// Where a fine-tuning run's data live: items placed greedily, in priority order,
// into the fastest memory level they may use and still fit (items are not split).

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/nn/model_spec.h"
#include "gapmodel/chip.h"
#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

// kFlash: the board's flash (GAP8's AI-deck: 64 MiB HyperFlash), read-only during a
// run; only the fine-tuning set may be streamed from it.
enum class MemoryLevel { kL1, kL2, kDram, kFlash };
inline constexpr int kMemoryLevels = 4;
std::string_view ToString(MemoryLevel level);

struct MemoryItem {
  std::string name;
  int64_t bytes = 0;
  std::vector<MemoryLevel> allowed;  // fastest first
};

struct Placement {
  MemoryItem item;
  bool placed = false;
  MemoryLevel level = MemoryLevel::kDram;  // where it went, or the last level it was refused by
  int64_t overflow_bytes = 0;              // not placed: bytes beyond what that level had left
};

struct MemoryPlan {
  std::vector<Placement> placements;
  int64_t capacity[kMemoryLevels] = {0, 0, 0, 0};  // by MemoryLevel
  int64_t used[kMemoryLevels] = {0, 0, 0, 0};

  bool fits() const;
  std::vector<const Placement*> Overflows() const;
  std::string OverflowSummary() const;  // "stored activations: 1,234 bytes over DRAM; ..."
};

// Places `items` in order into levels with the given capacities (bytes, by
// MemoryLevel; three entries: no flash). An item goes to the first allowed level with
// room for all of it.
MemoryPlan PlaceItems(const std::vector<MemoryItem>& items, std::span<const int64_t> capacity);

// What a fine-tuning run keeps in memory.
struct TrainingMemoryConfig {
  int64_t set_size = 0;  // frames in the fine-tuning set
  int64_t batch = 1;
  Precision parameter_precision = Precision::kFp32;   // weights, gradients, Adam moments
  Precision activation_precision = Precision::kFp32;  // stored activations and forward buffers
  int64_t frame_bytes_per_pixel = 1;  // the set's frames: 8 bit gray
  int64_t label_bytes = 0;            // per frame; 0: output size x 4 bytes (fp32 pose)
  int64_t odometry_bytes = 0;         // per frame; 0: 4-DOF pose (4 x fp32) + int64 timestamp
  // The set streamed from flash batch by batch instead of held in RAM (its read time
  // is not modelled: the cost model has no flash bandwidth).
  bool set_in_flash = false;
  // quant/'s integer trainer (docs/quant.md, "Formats") in place of parameter_precision:
  // weights as an int32 master and an int8 copy (5 B; batch-norm parameters, folded
  // into int32 multipliers and offsets, counted the same, no running statistics),
  // int64 gradients (8 B) and int64 Adam moments m and v (16 B) per trained parameter.
  bool integer_trainer = false;
};

// The items, in placement priority: gradients and Adam moments of the trained
// parameters (touched every step; may go to L1), all weights and BatchNorm running
// statistics, the forward pass's largest input+output pair for one frame, the
// stored activations of one batch, and the fine-tuning set (frames, labels, odometry).
std::vector<MemoryItem> TrainingMemoryItems(const nn::ModelSpec& spec, const StepCost& step,
                                            const TrainingMemoryConfig& config);

MemoryPlan PlanTrainingMemory(const nn::ModelSpec& spec, const StepCost& step, const TrainingMemoryConfig& config,
                              const Chip& chip);

// What a run can use on a chip: the requested batch with the set where requested when
// that fits; otherwise the largest batch up to the requested one that fits with the
// set in DRAM or streamed from flash (the larger batch first, then DRAM). Memory grows
// with the batch only, so the largest fitting batch is found by bisection.
struct MemoryFit {
  bool requested_fits = false;  // the request as given
  bool fits = false;            // some batch >= 1 fits
  int64_t batch = 0;            // the plan's (the requested one when nothing fits)
  bool set_in_flash = false;
  MemoryPlan requested;  // the request's placement
  MemoryPlan plan;       // the chosen one

  // "fits (batch 32, set in DRAM)", "does not fit at batch 32 (...); fits at batch 9,
  // set streamed from flash", "does not fit at any batch (...)".
  std::string Summary() const;
};

MemoryFit FitTrainingMemory(const nn::ModelSpec& spec, const StepCost& step, const TrainingMemoryConfig& config,
                            const Chip& chip);

nlohmann::json ToJson(const MemoryPlan& plan);
nlohmann::json ToJson(const MemoryFit& fit);

}  // namespace nanotune::gapmodel
