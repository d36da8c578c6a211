#pragma once
// `nanotune plan`: which fine-tuning runs fit a chip's memory and a time/energy
// budget, best first (by cost, or by the MAE measured in experiments).

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/nn/model_spec.h"
#include "core/nn/finetune_mode.h"
#include "gapmodel/chip.h"
#include "gapmodel/memory_plan.h"
#include "gapmodel/step_cost.h"
#include "gapmodel/time_model.h"

namespace nanotune::gapmodel {

// Expected MAE by (method, fine-tuning set size), averaged over the rows that share them.
using MaeTable = std::map<std::pair<nn::FineTuneMode, int64_t>, double>;

// Reads a results CSV (RFC 4180, as core/util/csv.h writes it) with a header naming
// at least the columns method, size and mae, in any order. The results.csv of
// `nanotune experiment` has more, and they are used: only rows whose `labels` column
// is `labels` count (a self-supervised MAE is not an ideal-label one), only `status` ok
// rows, only evaluations on the fine-tuning subject (`test_subject` = `subject`; table1
// also tests on the others), no baseline (`method` none), and `set_size` is the size
// when present (table2's t32+sc128 trains on 128 of 512 acquired frames). Throws
// std::runtime_error naming the file and line for an unreadable file, a missing column
// or a bad value, and when no row is left (naming the label setups there are).
MaeTable ReadResultsCsv(const std::string& path, const std::string& labels = "ideal");

struct PlanRequest {
  nn::ModelSpec spec;
  Chip chip;
  EfficiencyModel efficiency;
  std::vector<nn::FineTuneMode> methods;
  std::vector<int64_t> sizes;
  std::vector<int64_t> batches;  // combinations with batch > size are skipped
  int epochs = 5;
  std::optional<double> max_seconds;
  std::optional<double> max_joules;
  Precision activation_precision = Precision::kFp32;
  MaeTable expected_mae;  // empty: rank by cost
};

struct PlanCandidate {
  nn::FineTuneMode mode = nn::FineTuneMode::kAll;
  int64_t size = 0;
  int64_t batch = 0;
  RunEstimate run;
  MemoryPlan memory;
  bool set_in_flash = false;  // the set streamed from flash: it does not fit DRAM beside the rest
  std::optional<double> expected_mae;
  std::string dropped_because;  // empty for a usable candidate
};

struct PlanResult {
  std::vector<PlanCandidate> ranked;   // usable, best first
  std::vector<PlanCandidate> dropped;  // with the reason
};

// One run on a chip as it can go: where its data fit (FitTrainingMemory) and its time
// and energy at the batch that fits (the requested one when nothing does; Adam every
// batch). What `cost`, `compare` and `demo` print, and what `plan` ranks.
struct FittedRun {
  MemoryFit memory;
  RunEstimate run;
};
FittedRun EstimateFittedRun(const nn::ModelSpec& spec, const StepCost& step, int64_t frames, int epochs,
                            int64_t batch, Precision activations, const Chip& chip, const EfficiencyModel& efficiency);

// Ranking: by expected MAE when the request has any (candidates without a result
// come after those with one), then by energy, then by the memory used; without
// results by energy, then memory.
PlanResult Plan(const PlanRequest& request);

}  // namespace nanotune::gapmodel
