#pragma once
// Where a fine-tuning run's data live: items placed greedily, in priority order,
// into the fastest memory level they may use and still fit (items are not split).

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/nn/model_spec.h"
#include "gapmodel/chip.h"
#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

enum class MemoryLevel { kL1, kL2, kDram };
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
  int64_t capacity[3] = {0, 0, 0};  // by MemoryLevel
  int64_t used[3] = {0, 0, 0};

  bool fits() const;
  std::vector<const Placement*> Overflows() const;
  std::string OverflowSummary() const;  // "stored activations: 1,234 bytes over DRAM; ..."
};

// Places `items` in order into levels with the given capacities (bytes, by
// MemoryLevel). An item goes to the first allowed level with room for all of it.
MemoryPlan PlaceItems(const std::vector<MemoryItem>& items, const int64_t (&capacity)[3]);

// What a fine-tuning run keeps in memory.
struct TrainingMemoryConfig {
  int64_t set_size = 0;  // frames in the fine-tuning set
  int64_t batch = 1;
  Precision parameter_precision = Precision::kFp32;   // weights, gradients, Adam moments
  Precision activation_precision = Precision::kFp32;  // stored activations and forward buffers
  int64_t frame_bytes_per_pixel = 1;  // the set's frames: 8 bit gray
  int64_t label_bytes = 0;            // per frame; 0: output size x 4 bytes (fp32 pose)
  int64_t odometry_bytes = 0;         // per frame; 0: 4-DOF pose (4 x fp32) + int64 timestamp
};

// The items, in placement priority: gradients and Adam moments of the trained
// parameters (touched every step; may go to L1), all weights and BatchNorm running
// statistics, the forward pass's largest input+output pair for one frame, the
// stored activations of one batch, and the fine-tuning set (frames, labels, odometry).
std::vector<MemoryItem> TrainingMemoryItems(const nn::ModelSpec& spec, const StepCost& step,
                                            const TrainingMemoryConfig& config);

MemoryPlan PlanTrainingMemory(const nn::ModelSpec& spec, const StepCost& step, const TrainingMemoryConfig& config,
                              const Chip& chip);

nlohmann::json ToJson(const MemoryPlan& plan);

}  // namespace nanotune::gapmodel
