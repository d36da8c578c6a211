#include "gapmodel/memory_plan.h"

#include <gtest/gtest.h>

#include "core/nn/model_spec.h"

namespace nanotune::gapmodel {
namespace {

using L = MemoryLevel;
using nn::FineTuneMode;

TEST(MemoryPlanTest, ExactlyFullFits) {
  const int64_t capacity[3] = {100, 1000, 5000};
  const MemoryPlan plan = PlaceItems({{"a", 100, {L::kL1, L::kL2}}, {"b", 1000, {L::kL2}}, {"c", 5000, {L::kDram}}},
                                     capacity);
  EXPECT_TRUE(plan.fits());
  EXPECT_EQ(plan.placements[0].level, L::kL1);
  EXPECT_EQ(plan.placements[1].level, L::kL2);
  EXPECT_EQ(plan.placements[2].level, L::kDram);
  EXPECT_EQ(plan.used[0], 100);
  EXPECT_EQ(plan.used[1], 1000);
  EXPECT_EQ(plan.used[2], 5000);
}

TEST(MemoryPlanTest, OneByteOverIsReportedWithItsName) {
  const int64_t capacity[3] = {100, 1000, 5000};
  const MemoryPlan plan = PlaceItems({{"a", 100, {L::kL1}}, {"set", 5001, {L::kL2, L::kDram}}}, capacity);
  EXPECT_FALSE(plan.fits());
  ASSERT_EQ(plan.Overflows().size(), 1u);
  const Placement& over = *plan.Overflows()[0];
  EXPECT_EQ(over.item.name, "set");
  EXPECT_EQ(over.level, L::kDram);
  EXPECT_EQ(over.overflow_bytes, 1);
  EXPECT_EQ(plan.used[2], 0);  // nothing of it was placed
  EXPECT_NE(plan.OverflowSummary().find("set (5,001 B): 1 B over DRAM"), std::string::npos)
      << plan.OverflowSummary();
}

TEST(MemoryPlanTest, FallsThroughToTheNextLevel) {
  const int64_t capacity[3] = {100, 1000, 5000};
  const MemoryPlan plan = PlaceItems({{"a", 60, {L::kL1, L::kL2}}, {"b", 60, {L::kL1, L::kL2}}}, capacity);
  EXPECT_EQ(plan.placements[0].level, L::kL1);
  EXPECT_EQ(plan.placements[1].level, L::kL2);  // 120 > 100: not split, moved on
}

// Frontnet, fc method, 128 frames, batch 32, fp32 on GAP9, sizes by hand:
//   gradients 7,684 x 4 = 30,736; Adam 2 x 30,736 = 61,472 (both fit the 128 KiB L1);
//   weights (304,356 params + 2 x 480 BN statistics) x 4 = 1,221,264 -> L2;
//   forward buffers: BN 1 input + output, 2 x 32x48x80 x 4 = 983,040 -> no room in
//   L2 after the weights -> DRAM; stored activations 32 x 1,920 x 4 = 245,760 -> L2
//   (1,467,024 of 1,572,864); fine-tune set 128 x (160x96 + 16 label + 24 odometry)
//   = 1,971,200 -> DRAM.
TEST(MemoryPlanTest, FrontnetLastLayerPlanByHand) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kLastLayerOnly);
  const TrainingMemoryConfig config{.set_size = 128, .batch = 32};
  const std::vector<MemoryItem> items = TrainingMemoryItems(spec, step, config);
  ASSERT_EQ(items.size(), 6u);
  EXPECT_EQ(items[0].bytes, 30'736);
  EXPECT_EQ(items[1].bytes, 61'472);
  EXPECT_EQ(items[2].bytes, 1'221'264);
  EXPECT_EQ(items[3].bytes, 983'040);
  EXPECT_EQ(items[4].bytes, 245'760);
  EXPECT_EQ(items[5].bytes, 1'971'200);

  Chip chip = BuiltinChip("gap9");
  MemoryPlan plan = PlanTrainingMemory(spec, step, config, chip);
  ASSERT_TRUE(plan.fits());
  EXPECT_EQ(plan.placements[0].level, L::kL1);
  EXPECT_EQ(plan.placements[1].level, L::kL1);
  EXPECT_EQ(plan.placements[2].level, L::kL2);
  EXPECT_EQ(plan.placements[3].level, L::kDram);
  EXPECT_EQ(plan.placements[4].level, L::kL2);
  EXPECT_EQ(plan.placements[5].level, L::kDram);

  // DRAM exactly as large as what lands there fits; one byte less overflows by one.
  chip.dram_bytes = 983'040 + 1'971'200;
  EXPECT_TRUE(PlanTrainingMemory(spec, step, config, chip).fits());
  chip.dram_bytes -= 1;
  plan = PlanTrainingMemory(spec, step, config, chip);
  ASSERT_FALSE(plan.fits());
  ASSERT_EQ(plan.Overflows().size(), 1u);
  EXPECT_EQ(plan.Overflows()[0]->item.name, "fine-tune set");
  EXPECT_EQ(plan.Overflows()[0]->overflow_bytes, 1);
}

TEST(MemoryPlanTest, FullFineTuningBatch32DoesNotFitDramInFp32) {
  // 32 x 222,720 values x 4 bytes = 28.5 MB of stored activations, far over 8 MiB.
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kAll);
  const MemoryPlan plan =
      PlanTrainingMemory(spec, step, {.set_size = 128, .batch = 32}, BuiltinChip("gap9"));
  ASSERT_FALSE(plan.fits());
  EXPECT_EQ(plan.Overflows()[0]->item.name, "stored activations");
  EXPECT_EQ(plan.Overflows()[0]->item.bytes, 32 * 222'720 * 4);
}

TEST(MemoryPlanTest, RejectsBadConfig) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kAll);
  EXPECT_THROW(TrainingMemoryItems(spec, step, {.set_size = 0, .batch = 1}), std::invalid_argument);
  EXPECT_THROW(TrainingMemoryItems(spec, step, {.set_size = 1, .batch = 0}), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::gapmodel
