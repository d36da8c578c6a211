#include "core/experiments/experiment.h"

#include <cmath>
#include <set>
#include <tuple>

#include <gtest/gtest.h>

namespace nanotune::experiments {
namespace {

using data::LabelSetup;
using nn::FineTuneMode;

int FineTunes(const Experiment& e) {
  int n = 0;
  for (const RunSettings& s : e.grid) n += s.finetune;
  return n;
}

TEST(GridTest, Table2Is4MethodsBy2SizesBy2LabelKinds) {
  const Experiment e = MakeExperiment(ExperimentKind::kTable2);
  ASSERT_FALSE(e.grid.front().finetune);  // the baseline first
  EXPECT_EQ(FineTunes(e), 4 * 2 * 2);
  std::set<std::tuple<FineTuneMode, int, LabelSetup>> cells;
  for (const RunSettings& s : e.grid) {
    if (!s.finetune) continue;
    cells.insert({s.method, s.set_size, s.labels});
    EXPECT_DOUBLE_EQ(s.dt_s, 2.0);
    EXPECT_LE(s.size, s.rate_hz * 128.0 + 1e-9);
  }
  EXPECT_EQ(cells.size(), 16u);
  for (FineTuneMode m : {FineTuneMode::kAll, FineTuneMode::kBatchNormOnly, FineTuneMode::kLastLayerOnly,
                         FineTuneMode::kBiasOnly}) {
    EXPECT_TRUE(cells.count({m, 512, LabelSetup::kIdeal}));
    EXPECT_TRUE(cells.count({m, 128, LabelSetup::kIdeal}));
    EXPECT_TRUE(cells.count({m, 512, LabelSetup::kT32Sc}));     // SSL at 512
    EXPECT_TRUE(cells.count({m, 128, LabelSetup::kT32Sc128}));  // SSL at 128
  }
  EXPECT_TRUE(e.skipped.empty());
}

TEST(GridTest, SetSizeSkipsSizesTheSegmentCannotHold) {
  const Experiment e = MakeExperiment(ExperimentKind::kSetSize);
  // Sizes 16..512 (6) at 0.5, 1, 2, 4 Hz over 128 s: at most 64, 128, 256, 512 frames.
  EXPECT_EQ(FineTunes(e), 3 + 4 + 5 + 6);
  EXPECT_EQ(e.skipped.size(), 3u + 2u + 1u);
  for (const SkippedSetting& skip : e.skipped) {
    EXPECT_GT(skip.settings.size, skip.settings.rate_hz * 128.0);
    EXPECT_NE(skip.reason.find("128 s segment"), std::string::npos) << skip.reason;
  }
  for (const RunSettings& s : e.grid) {
    if (s.finetune) {
      EXPECT_EQ(s.method, FineTuneMode::kAll);
      EXPECT_EQ(s.labels, LabelSetup::kIdeal);
    }
  }
}

TEST(GridTest, MethodsLossesAndTable1) {
  const Experiment methods = MakeExperiment(ExperimentKind::kMethods);
  EXPECT_EQ(FineTunes(methods), 5 * 5);  // 5 methods x sizes 32..512
  for (const RunSettings& s : methods.grid) {
    if (s.finetune) {
      EXPECT_NEAR(s.flight_seconds(), 128.0, 1e-9);  // the whole segment
    }
  }
  const Experiment losses = MakeExperiment(ExperimentKind::kLosses);
  EXPECT_EQ(FineTunes(losses), 1 + 6 * 4);  // ideal once; 6 state-consistency setups x 4 dt
  const Experiment table1 = MakeExperiment(ExperimentKind::kTable1, {.real_world_model = true});
  EXPECT_TRUE(table1.cross_subject);
  ASSERT_EQ(table1.grid.size(), 3u);
  EXPECT_EQ(table1.grid[1].start, StartModel::kRealWorld);
  EXPECT_EQ(table1.grid[2].size, 512);
  EXPECT_DOUBLE_EQ(table1.grid[2].rate_hz, 4.0);
}

TEST(GridTest, QuickGridsAreSmaller) {
  for (ExperimentKind kind : AllExperiments()) {
    EXPECT_LE(MakeExperiment(kind, {.quick = true}).grid.size(), MakeExperiment(kind).grid.size()) << ToString(kind);
  }
  EXPECT_LT(FineTunes(MakeExperiment(ExperimentKind::kSetSize, {.quick = true})), 18);
}

TEST(GridTest, SweepIsTheProductOfItsAxesWithoutRepeatingIrrelevantOnes) {
  GridOptions options;
  options.sweep.labels = {LabelSetup::kIdeal, LabelSetup::kT32Sc};
  options.sweep.lrs = {1e-3, 3e-4};
  options.sweep.epochs = {1, 5};
  options.sweep.lambda_scs = {1.0, 10.0};
  options.sweep.dts_s = {1.0, 2.0};
  const Experiment e = MakeExperiment(ExperimentKind::kSweep, options);
  // ideal: 2 lr x 2 epochs (dt and lambda_sc do not change it); t32+sc: x 2 lambda_sc x 2 dt.
  EXPECT_EQ(FineTunes(e), 2 * 2 + 2 * 2 * 2 * 2);
  std::set<std::tuple<LabelSetup, double, int, double, double>> points;
  for (const RunSettings& s : e.grid) {
    if (s.finetune) points.insert({s.labels, s.lr, s.epochs, s.lambda_sc, s.dt_s});
  }
  EXPECT_EQ(points.size(), 20u);  // all distinct
  EXPECT_TRUE(points.count({LabelSetup::kT32Sc, 3e-4, 5, 10.0, 1.0}));
  EXPECT_TRUE(points.count({LabelSetup::kIdeal, 3e-4, 1, 1.0, 1.0}));
  // Descriptions tell the points apart.
  std::set<std::string> names;
  for (const RunSettings& s : e.grid) names.insert(s.Describe());
  EXPECT_EQ(names.size(), e.grid.size());

  options.sweep.lrs = {1e-3, std::nan("")};
  try {
    MakeExperiment(ExperimentKind::kSweep, options);
    FAIL();
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("--lr nan"), std::string::npos) << error.what();
  }
  options.sweep.lrs = {1e-3};
  options.sweep.epochs = {};
  EXPECT_THROW(MakeExperiment(ExperimentKind::kSweep, options), std::invalid_argument);
}

TEST(GridTest, EpochsAreAGridSetting) {
  const Experiment e = MakeExperiment(ExperimentKind::kTable1, {.epochs = 3});
  EXPECT_EQ(e.grid[0].epochs, 0);  // the baseline does not train
  EXPECT_EQ(e.grid[1].epochs, 3);
  EXPECT_THROW(MakeExperiment(ExperimentKind::kTable1, {.epochs = 0}), std::invalid_argument);
}

TEST(GridTest, NamesParse) {
  for (ExperimentKind kind : AllExperiments()) EXPECT_EQ(ParseExperiment(ToString(kind)), kind);
  try {
    ParseExperiment("table3");
    FAIL();
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("set-size"), std::string::npos);
  }
}

}  // namespace
}  // namespace nanotune::experiments
