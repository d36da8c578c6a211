#include "gapmodel/memory_plan.h"

#include <algorithm>
#include <stdexcept>

#include "gapmodel/units.h"

namespace nanotune::gapmodel {

std::string_view ToString(MemoryLevel level) {
  switch (level) {
    case MemoryLevel::kL1: return "L1";
    case MemoryLevel::kL2: return "L2";
    case MemoryLevel::kDram: return "DRAM";
    case MemoryLevel::kFlash: return "flash";
  }
  return "?";
}

bool MemoryPlan::fits() const { return Overflows().empty(); }

std::vector<const Placement*> MemoryPlan::Overflows() const {
  std::vector<const Placement*> out;
  for (const auto& p : placements) {
    if (!p.placed) out.push_back(&p);
  }
  return out;
}

std::string MemoryPlan::OverflowSummary() const {
  std::string out;
  for (const Placement* p : Overflows()) {
    if (!out.empty()) out += "; ";
    out += p->item.name + " (" + FormatByteCount(p->item.bytes) + "): " + FormatByteCount(p->overflow_bytes) +
           " over " + std::string(ToString(p->level));
  }
  return out;
}

MemoryPlan PlaceItems(const std::vector<MemoryItem>& items, std::span<const int64_t> capacity) {
  if (capacity.size() < 3 || capacity.size() > kMemoryLevels) {
    throw std::invalid_argument("memory plan: " + std::to_string(capacity.size()) + " capacities (need 3 or 4)");
  }
  MemoryPlan plan;
  std::copy(capacity.begin(), capacity.end(), plan.capacity);
  for (const MemoryItem& item : items) {
    if (item.bytes < 0) throw std::invalid_argument("memory item " + item.name + " has a negative size");
    if (item.allowed.empty()) throw std::invalid_argument("memory item " + item.name + " has no allowed level");
    Placement placement{.item = item};
    for (MemoryLevel level : item.allowed) {
      const int l = static_cast<int>(level);
      placement.level = level;
      if (plan.used[l] + item.bytes <= plan.capacity[l]) {
        plan.used[l] += item.bytes;
        placement.placed = true;
        break;
      }
    }
    if (!placement.placed) {
      // Reported against the slowest (largest) level the item may use.
      const int l = static_cast<int>(placement.level);
      placement.overflow_bytes = plan.used[l] + item.bytes - plan.capacity[l];
    }
    plan.placements.push_back(std::move(placement));
  }
  return plan;
}

std::vector<MemoryItem> TrainingMemoryItems(const nn::ModelSpec& spec, const StepCost& step,
                                            const TrainingMemoryConfig& config) {
  if (config.set_size <= 0) throw std::invalid_argument("fine-tuning set size must be > 0");
  if (config.batch <= 0) throw std::invalid_argument("batch size must be > 0");
  const int64_t param_bytes = BytesPerValue(config.parameter_precision);
  const int64_t activation_bytes = BytesPerValue(config.activation_precision);
  int64_t running_statistics = 0;
  int64_t largest_forward_pair = 0;
  for (const auto& layer : spec.layers) {
    if (layer.kind == nn::LayerKind::kBatchNorm2d) running_statistics += 2 * layer.input.c;
    largest_forward_pair = std::max(largest_forward_pair, layer.input.count() + layer.output.count());
  }
  const int64_t label_bytes = config.label_bytes > 0 ? config.label_bytes : int64_t{spec.output().count()} * 4;
  const int64_t odometry_bytes = config.odometry_bytes > 0 ? config.odometry_bytes : 4 * 4 + 8;
  const int64_t frame_bytes = spec.input.count() * config.frame_bytes_per_pixel;

  using L = MemoryLevel;
  const std::vector<L> any = {L::kL1, L::kL2, L::kDram};
  const std::vector<L> off_l1 = {L::kL2, L::kDram};
  const int64_t gradient_bytes = config.integer_trainer ? 8 : param_bytes;
  const int64_t moment_bytes = config.integer_trainer ? 2 * 8 : 2 * param_bytes;
  const int64_t weight_bytes = config.integer_trainer ? spec.ParameterCount() * (4 + 1)
                                                      : (spec.ParameterCount() + running_statistics) * param_bytes;
  return {
      {"gradients", step.trainable_params * gradient_bytes, any},
      {"adam moments", step.trainable_params * moment_bytes, any},
      {"weights", weight_bytes, off_l1},
      {"forward buffers", largest_forward_pair * activation_bytes, off_l1},
      {"stored activations", config.batch * step.stored.Bytes(config.activation_precision), off_l1},
      {"fine-tune set", config.set_size * (frame_bytes + label_bytes + odometry_bytes),
       config.set_in_flash ? std::vector<L>{L::kFlash} : off_l1},
  };
}

MemoryPlan PlanTrainingMemory(const nn::ModelSpec& spec, const StepCost& step, const TrainingMemoryConfig& config,
                              const Chip& chip) {
  const int64_t capacity[kMemoryLevels] = {chip.l1_bytes, chip.l2_bytes, chip.dram_bytes, chip.flash_bytes};
  return PlaceItems(TrainingMemoryItems(spec, step, config), capacity);
}

MemoryFit FitTrainingMemory(const nn::ModelSpec& spec, const StepCost& step, const TrainingMemoryConfig& config,
                            const Chip& chip) {
  MemoryFit fit;
  fit.batch = config.batch;
  fit.set_in_flash = config.set_in_flash;
  fit.requested = PlanTrainingMemory(spec, step, config, chip);
  fit.plan = fit.requested;
  fit.requested_fits = fit.fits = fit.requested.fits();
  if (fit.fits) return fit;
  for (const bool flash : {false, true}) {
    if (!flash && config.set_in_flash) continue;  // asked for flash: RAM is no better
    TrainingMemoryConfig c = config;
    c.set_in_flash = flash;
    auto plan_at = [&](int64_t batch) {
      c.batch = batch;
      return PlanTrainingMemory(spec, step, c, chip);
    };
    if (!plan_at(1).fits()) continue;
    int64_t lo = 1, hi = config.batch;  // fits at lo; the largest fitting batch is below hi or hi itself
    while (lo < hi) {
      const int64_t mid = lo + (hi - lo + 1) / 2;
      if (plan_at(mid).fits()) {
        lo = mid;
      } else {
        hi = mid - 1;
      }
    }
    if (!fit.fits || lo > fit.batch) {
      fit.fits = true;
      fit.batch = lo;
      fit.set_in_flash = flash;
      fit.plan = plan_at(lo);
    }
  }
  return fit;
}

std::string MemoryFit::Summary() const {
  const auto where = [](bool flash) { return flash ? "set streamed from flash" : "set in DRAM"; };
  if (requested_fits) return "fits (batch " + std::to_string(batch) + ", " + where(set_in_flash) + ")";
  std::string out = "does not fit (" + requested.OverflowSummary() + ")";
  if (!fits) return out + "; no batch fits";
  return out + "; fits at batch " + std::to_string(batch) + ", " + where(set_in_flash);
}

nlohmann::json ToJson(const MemoryPlan& plan) {
  nlohmann::json items = nlohmann::json::array();
  for (const auto& p : plan.placements) {
    nlohmann::json item = {{"name", p.item.name}, {"bytes", p.item.bytes}, {"placed", p.placed}};
    if (p.placed) {
      item["level"] = ToString(p.level);
    } else {
      item["overflow_level"] = ToString(p.level);
      item["overflow_bytes"] = p.overflow_bytes;
    }
    items.push_back(item);
  }
  nlohmann::json levels = nlohmann::json::object();
  for (MemoryLevel level : {MemoryLevel::kL1, MemoryLevel::kL2, MemoryLevel::kDram, MemoryLevel::kFlash}) {
    const int l = static_cast<int>(level);
    levels[std::string(ToString(level))] = {{"capacity_bytes", plan.capacity[l]}, {"used_bytes", plan.used[l]}};
  }
  return {{"fits", plan.fits()}, {"levels", levels}, {"items", items}};
}

nlohmann::json ToJson(const MemoryFit& fit) {
  return {{"requested_fits", fit.requested_fits},
          {"fits", fit.fits},
          {"batch", fit.batch},
          {"set", fit.set_in_flash ? "flash" : "DRAM"},
          {"summary", fit.Summary()}};
}

}  // namespace nanotune::gapmodel
