#include "gapmodel/planner.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <optional>
#include <set>
#include <stdexcept>

#include "core/util/csv.h"

#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

namespace {

int64_t TotalUsed(const MemoryPlan& plan) { return plan.used[0] + plan.used[1] + plan.used[2]; }

std::string Trimmed(const std::string& text) {
  const auto begin = text.find_first_not_of(" \t\r");
  const auto end = text.find_last_not_of(" \t\r");
  return begin == std::string::npos ? "" : text.substr(begin, end - begin + 1);
}

}  // namespace

MaeTable ReadResultsCsv(const std::string& path, const std::string& labels) {
  CsvTable table;
  try {
    table = ReadCsv(path);
  } catch (const std::runtime_error&) {
    throw std::runtime_error("cannot read results file " + path);
  }
  if (table.header.empty()) throw std::runtime_error("results file " + path + " is empty");
  for (std::string& name : table.header) name = Trimmed(name);
  auto find = [&](const std::string& name) -> std::optional<std::size_t> {
    const auto it = std::find(table.header.begin(), table.header.end(), name);
    if (it == table.header.end()) return std::nullopt;
    return static_cast<std::size_t>(it - table.header.begin());
  };
  auto column = [&](const std::string& name) {
    const std::optional<std::size_t> index = find(name);
    if (!index) {
      throw std::runtime_error("results file " + path + ": header has no '" + name +
                               "' column (needs method, size, mae)");
    }
    return *index;
  };
  const std::size_t method_col = column("method"), mae_col = column("mae");
  const std::optional<std::size_t> set_size_col = find("set_size");
  const std::size_t size_col = set_size_col ? *set_size_col : column("size");
  const std::optional<std::size_t> labels_col = find("labels"), status_col = find("status");
  const std::optional<std::size_t> subject_col = find("subject"), test_subject_col = find("test_subject");
  if (table.dropped_lines > 0) {
    throw std::runtime_error("results file " + path + ": " + std::to_string(table.dropped_lines) +
                             " line(s) do not have the header's " + std::to_string(table.header.size()) +
                             " fields (a file cut short, or not CSV)");
  }
  std::map<std::pair<nn::FineTuneMode, int64_t>, std::pair<double, int>> sums;
  std::set<std::string> other_labels;
  for (std::size_t row = 0; row < table.rows.size(); ++row) {
    std::vector<std::string> fields = table.rows[row];
    for (std::string& field : fields) field = Trimmed(field);
    // The header is line 1 (a quoted line break inside a field would shift this).
    const std::string where = "results file " + path + " line " + std::to_string(row + 2);
    if (fields[method_col] == "none") continue;  // a baseline: no fine-tuning to plan
    if (status_col && fields[*status_col] != "ok") continue;
    if (subject_col && test_subject_col && fields[*subject_col] != fields[*test_subject_col]) continue;
    if (labels_col && fields[*labels_col] != labels) {
      other_labels.insert(fields[*labels_col]);
      continue;
    }
    nn::FineTuneMode mode;
    try {
      mode = nn::ParseFineTuneMode(fields[method_col]);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(where + ": " + e.what());
    }
    int64_t size = 0;
    const std::string& size_text = fields[size_col];
    const auto size_parse = std::from_chars(size_text.data(), size_text.data() + size_text.size(), size);
    if (size_parse.ec != std::errc() || size_parse.ptr != size_text.data() + size_text.size() || size <= 0) {
      throw std::runtime_error(where + ": size '" + size_text + "' is not a positive integer");
    }
    double mae = 0;
    const std::string& mae_text = fields[mae_col];
    const auto mae_parse = std::from_chars(mae_text.data(), mae_text.data() + mae_text.size(), mae);
    if (mae_parse.ec != std::errc() || mae_parse.ptr != mae_text.data() + mae_text.size() || !(mae >= 0) ||
        !std::isfinite(mae)) {
      throw std::runtime_error(where + ": mae '" + mae_text + "' is not a finite non-negative number");
    }
    auto& [sum, count] = sums[{mode, size}];
    sum += mae;
    ++count;
  }
  if (sums.empty() && !other_labels.empty()) {
    std::string found;
    for (const std::string& l : other_labels) found += (found.empty() ? "" : ", ") + l;
    throw std::runtime_error("results file " + path + " has no fine-tuning rows with labels '" + labels +
                             "' (it has: " + found + ")");
  }
  MaeTable result;
  for (const auto& [key, sum_count] : sums) result[key] = sum_count.first / sum_count.second;
  return result;
}

FittedRun EstimateFittedRun(const nn::ModelSpec& spec, const StepCost& step, int64_t frames, int epochs,
                            int64_t batch, Precision activations, const Chip& chip, const EfficiencyModel& efficiency) {
  FittedRun out;
  // int8 is the integer trainer (its kernels' rates, its parameter formats).
  out.memory = FitTrainingMemory(spec, step,
                                 {.set_size = frames, .batch = batch, .activation_precision = activations,
                                  .integer_trainer = activations == Precision::kInt8},
                                 chip);
  out.run = EstimateRun(step, frames, epochs, out.memory.batch, chip, efficiency);
  return out;
}

PlanResult Plan(const PlanRequest& request) {
  if (request.methods.empty() || request.sizes.empty() || request.batches.empty()) {
    throw std::invalid_argument("plan: need at least one method, set size and batch size");
  }
  PlanResult result;
  for (nn::FineTuneMode mode : request.methods) {
    const StepCost step = ComputeStepCost(request.spec, mode);
    for (int64_t size : request.sizes) {
      for (int64_t batch : request.batches) {
        if (batch > size) continue;
        PlanCandidate c;
        c.mode = mode;
        c.size = size;
        c.batch = batch;
        c.run = EstimateRun(step, size, request.epochs, batch, request.chip, request.efficiency);
        // The set in DRAM, or streamed from flash when that is what fits (FitTrainingMemory's
        // rule at this batch, so `cost` and `plan` agree).
        TrainingMemoryConfig memory{.set_size = size, .batch = batch,
                                    .activation_precision = request.activation_precision,
                                    .integer_trainer = request.activation_precision == Precision::kInt8};
        c.memory = PlanTrainingMemory(request.spec, step, memory, request.chip);
        std::string streamed_overflow;
        if (!c.memory.fits()) {
          memory.set_in_flash = true;
          MemoryPlan streamed = PlanTrainingMemory(request.spec, step, memory, request.chip);
          if (streamed.fits()) {
            c.memory = std::move(streamed);
            c.set_in_flash = true;
          } else {
            streamed_overflow = "; with the set streamed from flash: " + streamed.OverflowSummary();
          }
        }
        if (auto it = request.expected_mae.find({mode, size}); it != request.expected_mae.end()) {
          c.expected_mae = it->second;
        }
        char budget[128];
        if (!c.memory.fits()) {
          c.dropped_because = "memory: " + c.memory.OverflowSummary() + streamed_overflow;
        } else if (request.max_seconds && c.run.seconds > *request.max_seconds) {
          std::snprintf(budget, sizeof budget, "time: %.1f s > %.1f s", c.run.seconds, *request.max_seconds);
          c.dropped_because = budget;
        } else if (request.max_joules && c.run.joules > *request.max_joules) {
          std::snprintf(budget, sizeof budget, "energy: %.2f J > %.2f J", c.run.joules, *request.max_joules);
          c.dropped_because = budget;
        }
        (c.dropped_because.empty() ? result.ranked : result.dropped).push_back(std::move(c));
      }
    }
  }
  const bool by_mae = !request.expected_mae.empty();
  std::stable_sort(result.ranked.begin(), result.ranked.end(), [by_mae](const PlanCandidate& a, const PlanCandidate& b) {
    if (by_mae && a.expected_mae.has_value() != b.expected_mae.has_value()) return a.expected_mae.has_value();
    if (by_mae && a.expected_mae && *a.expected_mae != *b.expected_mae) return *a.expected_mae < *b.expected_mae;
    if (a.run.joules != b.run.joules) return a.run.joules < b.run.joules;
    return TotalUsed(a.memory) < TotalUsed(b.memory);
  });
  return result;
}

}  // namespace nanotune::gapmodel
