#include "gapmodel/planner.h"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

namespace {

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::stringstream stream(line);
  while (std::getline(stream, field, ',')) {
    const auto begin = field.find_first_not_of(" \t\r");
    const auto end = field.find_last_not_of(" \t\r");
    fields.push_back(begin == std::string::npos ? "" : field.substr(begin, end - begin + 1));
  }
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

int64_t TotalUsed(const MemoryPlan& plan) { return plan.used[0] + plan.used[1] + plan.used[2]; }

}  // namespace

MaeTable ReadResultsCsv(const std::string& path) {
  std::ifstream file(path);
  if (!file) throw std::runtime_error("cannot read results file " + path);
  std::string line;
  if (!std::getline(file, line)) throw std::runtime_error("results file " + path + " is empty");
  const std::vector<std::string> header = SplitCsvLine(line);
  auto column = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    if (it == header.end()) {
      throw std::runtime_error("results file " + path + ": header has no '" + name +
                               "' column (needs method, size, mae)");
    }
    return static_cast<std::size_t>(it - header.begin());
  };
  const std::size_t method_col = column("method"), size_col = column("size"), mae_col = column("mae");
  std::map<std::pair<nn::FineTuneMode, int64_t>, std::pair<double, int>> sums;
  for (int line_number = 2; std::getline(file, line); ++line_number) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::vector<std::string> fields = SplitCsvLine(line);
    const std::string where = "results file " + path + " line " + std::to_string(line_number);
    if (fields.size() < header.size()) throw std::runtime_error(where + ": has fewer fields than the header");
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
    if (mae_parse.ec != std::errc() || mae_parse.ptr != mae_text.data() + mae_text.size() || !(mae >= 0)) {
      throw std::runtime_error(where + ": mae '" + mae_text + "' is not a non-negative number");
    }
    auto& [sum, count] = sums[{mode, size}];
    sum += mae;
    ++count;
  }
  MaeTable table;
  for (const auto& [key, sum_count] : sums) table[key] = sum_count.first / sum_count.second;
  return table;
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
        c.memory = PlanTrainingMemory(request.spec, step,
                                      {.set_size = size, .batch = batch,
                                       .activation_precision = request.activation_precision},
                                      request.chip);
        if (auto it = request.expected_mae.find({mode, size}); it != request.expected_mae.end()) {
          c.expected_mae = it->second;
        }
        char budget[128];
        if (!c.memory.fits()) {
          c.dropped_because = "memory: " + c.memory.OverflowSummary();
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
