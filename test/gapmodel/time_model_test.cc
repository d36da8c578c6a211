#include "gapmodel/time_model.h"

#include <cmath>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "core/nn/model_spec.h"
#include "gapmodel/paper_table2.h"

namespace nanotune::gapmodel {
namespace {

using nn::FineTuneMode;

// Table II's times, typed in here from the paper as m:ss (GAP9, GAP8) for 512 and
// 128 frames: independent of the library's copy.
struct PaperTimes {
  FineTuneMode mode;
  int gap9_512, gap8_512, gap9_128, gap8_128;
};
constexpr PaperTimes kTimes[] = {
    {FineTuneMode::kAll, 2 * 60 + 3, 86 * 60 + 51, 31, 21 * 60 + 43},
    {FineTuneMode::kBatchNormOnly, 89, 62 * 60 + 46, 22, 15 * 60 + 42},
    {FineTuneMode::kLastLayerOnly, 32, 22 * 60 + 40, 8, 5 * 60 + 40},
    {FineTuneMode::kBiasOnly, 89, 62 * 60 + 31, 22, 15 * 60 + 38},
};

TEST(TimeModelTest, EveryTableTwoTimeWithinFivePercent) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const EfficiencyModel& model = PaperCalibration().model;
  const Chip gap9 = BuiltinChip("gap9"), gap8 = BuiltinChip("gap8");
  int checked = 0;
  for (const PaperTimes& t : kTimes) {
    const StepCost step = ComputeStepCost(spec, t.mode);
    const std::pair<int64_t, std::pair<int, int>> runs[] = {{512, {t.gap9_512, t.gap8_512}},
                                                            {128, {t.gap9_128, t.gap8_128}}};
    for (const auto& [frames, times] : runs) {
      const double s9 = EstimateRun(step, frames, 5, 0, gap9, model).seconds;
      const double s8 = EstimateRun(step, frames, 5, 0, gap8, model).seconds;
      EXPECT_NEAR(s9 / times.first, 1, 0.05) << nn::ToString(t.mode) << " " << frames << " GAP9";
      EXPECT_NEAR(s8 / times.second, 1, 0.05) << nn::ToString(t.mode) << " " << frames << " GAP8";
      checked += 2;
    }
  }
  EXPECT_EQ(checked, 16);
  EXPECT_LT(PaperCalibration().max_abs_relative_error, 0.05);
  EXPECT_EQ(PaperCalibration().relative_errors.size(), 16u);
}

// Leave-one-out: fitted on 15 of Table II's 16 times, the model predicts the 16th
// within 5%, for each of the 16 (a fit that only memorised its inputs would not).
TEST(TimeModelTest, EachTableTwoTimeIsPredictedWithinFivePercentWhenLeftOutOfTheFit) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const Chip gap9 = BuiltinChip("gap9"), gap8 = BuiltinChip("gap8");
  std::vector<TimingObservation> all;
  std::vector<StepCost> steps;
  for (const PaperTimes& t : kTimes) {
    const StepCost step = ComputeStepCost(spec, t.mode);
    for (const auto& [frames, s9, s8] : {std::tuple{512, t.gap9_512, t.gap8_512}, {128, t.gap9_128, t.gap8_128}}) {
      all.push_back({step.macs, frames, 5, gap9, static_cast<double>(s9)});
      steps.push_back(step);
      all.push_back({step.macs, frames, 5, gap8, static_cast<double>(s8)});
      steps.push_back(step);
    }
  }
  ASSERT_EQ(all.size(), 16u);
  for (size_t left_out = 0; left_out < all.size(); ++left_out) {
    std::vector<TimingObservation> rest;
    for (size_t k = 0; k < all.size(); ++k) {
      if (k != left_out) rest.push_back(all[k]);
    }
    const Calibration fit = Calibrate(rest);
    const TimingObservation& o = all[left_out];
    const double predicted = EstimateRun(steps[left_out], o.frames, o.epochs, 0, o.chip, fit.model).seconds;
    EXPECT_NEAR(predicted / o.seconds, 1.0, 0.05)
        << "left out #" << left_out << ": " << o.chip.name << ", " << o.frames << " frames";
  }
}

TEST(TimeModelTest, CalibratedRatesArePhysicallyPlausible) {
  const EfficiencyModel& model = PaperCalibration().model;
  const MacRates gap9 = model.ClusterRates(BuiltinChip("gap9"));
  // DESIGN.md: ~3.0 MAC/cycle effective on GAP9, below PULP-TrainLib's conv peaks
  // (5.3 forward, 4.6 backward).
  EXPECT_GT(gap9.forward, 2.5);
  EXPECT_LT(gap9.forward, 5.3);
  EXPECT_GT(gap9.input_grad, 2.5);
  EXPECT_LT(gap9.input_grad, 4.6);
  EXPECT_LT(gap9.weight_grad, 4.6);
  // ~0.15 MAC/cycle on GAP8: software floating point is more than 10x slower.
  const MacRates gap8 = model.ClusterRates(BuiltinChip("gap8"));
  EXPECT_NEAR(gap8.forward, 0.15, 0.02);
  EXPECT_GT(model.soft_float_factor, 10);
}

TEST(TimeModelTest, CalibrateRecoversAKnownModel) {
  // Synthetic observations from a known model must be fitted back exactly.
  EfficiencyModel truth;
  truth.per_core = {0.5, 0.25, 0.2};
  truth.soft_float_factor = 12;
  Chip fpu = BuiltinChip("gap9"), soft = BuiltinChip("gap8");
  std::vector<TimingObservation> obs;
  const MacCounts mixes[] = {
      {.forward = 1'000'000}, {.forward = 500'000, .input_grad = 2'000'000},
      {.forward = 100'000, .input_grad = 300'000, .weight_grad = 900'000}};
  for (const MacCounts& m : mixes) {
    for (const Chip* chip : {&fpu, &soft}) {
      StepCost step;
      step.macs = m;
      obs.push_back({m, 100, 2, *chip, EstimateRun(step, 100, 2, 0, *chip, truth).seconds});
    }
  }
  const Calibration fit = Calibrate(obs);
  EXPECT_NEAR(fit.model.per_core.forward, 0.5, 1e-6);
  EXPECT_NEAR(fit.model.per_core.input_grad, 0.25, 1e-6);
  EXPECT_NEAR(fit.model.per_core.weight_grad, 0.2, 1e-6);
  EXPECT_NEAR(fit.model.soft_float_factor, 12, 1e-4);
  EXPECT_LT(fit.max_abs_relative_error, 1e-6);
}

TEST(TimeModelTest, CalibrateNeedsThreeMixes) {
  const MacCounts m{.forward = 1000};
  const Chip chip = BuiltinChip("gap9");
  EXPECT_THROW(Calibrate({{m, 1, 1, chip, 1.0}, {m, 2, 1, chip, 2.0}, {m, 3, 1, chip, 3.0}}),
               std::invalid_argument);
}

TEST(TimeModelTest, EnergyIsTimeTimesPowerAndFlightShare) {
  const Chip gap9 = BuiltinChip("gap9");
  const StepCost step = ComputeStepCost(nn::FrontnetSpec(), FineTuneMode::kBatchNormOnly);
  const RunEstimate run = EstimateRun(step, 128, 5, 0, gap9, PaperCalibration().model);
  EXPECT_DOUBLE_EQ(run.joules, run.seconds * 0.066);
  EXPECT_DOUBLE_EQ(run.flight_time_share, run.seconds / 420);
  EXPECT_NEAR(run.battery_share, run.joules / (0.380 * 3.7 * 3600), 1e-15);
}

TEST(TimeModelTest, ChipOverrideRatesAreUsed) {
  Chip chip = BuiltinChip("gap9");
  chip.mac_per_cycle = MacRates{1.0, 1.0, 1.0};
  StepCost step;
  step.macs.forward = 370;
  step.macs.input_grad = 370;
  // 740 MACs per frame at 1 MAC/cycle and 370 MHz: 2 us per frame, x 10 frames x 1 epoch.
  EXPECT_NEAR(EstimateRun(step, 10, 1, 0, chip, PaperCalibration().model).seconds, 20e-6, 1e-15);
}

TEST(TimeModelTest, OptimizerStepsRoundUp) {
  Chip chip = BuiltinChip("gap9");
  chip.mac_per_cycle = MacRates{1.0, 1.0, 1.0};
  StepCost step;
  step.trainable_params = 100;
  const RunEstimate run = EstimateRun(step, 10, 3, 4, chip, PaperCalibration().model);
  EXPECT_EQ(run.optimizer_steps, 3 * 3);  // ceil(10 / 4) per epoch
  EXPECT_DOUBLE_EQ(run.optimizer_macs, 9.0 * 100 * kAdamMacsPerParameter);
  EXPECT_THROW(EstimateRun(step, 0, 1, 1, chip, PaperCalibration().model), std::invalid_argument);
}

TEST(TimeModelTest, Table2JsonHasTheRequiredFields) {
  const auto json = ToJson(ReproduceTable2(nn::FrontnetSpec(), PaperCalibration().model));
  ASSERT_TRUE(json.is_array());
  ASSERT_EQ(json.size(), 8u);
  for (const auto& row : json) {
    for (const char* key : {"method", "size", "params", "activations_kb", "mmac_per_frame", "gap9_seconds",
                            "gap8_seconds", "paper", "relative_difference"}) {
      EXPECT_TRUE(row.contains(key)) << key;
    }
  }
  EXPECT_EQ(json[0]["method"], "all");
  EXPECT_EQ(json[0]["params"], 304356);
  EXPECT_DOUBLE_EQ(json[0]["activations_kb"].get<double>(), 217.5);
}

}  // namespace
}  // namespace nanotune::gapmodel
