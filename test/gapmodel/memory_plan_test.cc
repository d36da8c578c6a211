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

// The fc plan by hand above (gap9, 128 frames, fp32) with smaller memories. Each
// stored frame is 1,920 x 4 = 7,680 bytes; the weights fill L2 to 1,221,264.
TEST(MemoryFitTest, StreamsTheSetFromFlashWhenItDoesNotFitDram) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kLastLayerOnly);
  Chip chip = BuiltinChip("gap9");
  chip.dram_bytes = 983'040 + 1'971'200 - 1;  // the forward buffers and one byte less than the set
  const MemoryFit fit = FitTrainingMemory(spec, step, {.set_size = 128, .batch = 32}, chip);
  EXPECT_FALSE(fit.requested_fits);
  ASSERT_TRUE(fit.fits);
  EXPECT_EQ(fit.batch, 32);  // the batch is not what overflows
  EXPECT_TRUE(fit.set_in_flash);
  EXPECT_EQ(fit.plan.placements[5].level, L::kFlash);
  EXPECT_EQ(fit.plan.used[static_cast<int>(L::kFlash)], 1'971'200);
  EXPECT_NE(fit.Summary().find("fits at batch 32, set streamed from flash"), std::string::npos) << fit.Summary();
}

TEST(MemoryFitTest, LargestBatchThatFitsAndTheLargerBatchWins) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kLastLayerOnly);
  Chip chip = BuiltinChip("gap9");
  chip.l2_bytes = 1'221'264 + 10 * 7'680;  // room for the stored activations of 10 frames
  chip.dram_bytes = 983'040;               // the forward buffers only
  MemoryFit fit = FitTrainingMemory(spec, step, {.set_size = 128, .batch = 32}, chip);
  ASSERT_TRUE(fit.fits);
  EXPECT_EQ(fit.batch, 10);  // batch 11 needs 84,480 of L2's 76,800 free, and DRAM is full
  EXPECT_TRUE(fit.set_in_flash);
  // With the set's room in DRAM too: the set in DRAM allows batch 10 (batch 11's stored
  // activations go to DRAM and leave the set 84,480 bytes short); the set in flash
  // leaves DRAM to every batch up to 32: the larger batch is taken.
  chip.dram_bytes = 983'040 + 1'971'200;
  fit = FitTrainingMemory(spec, step, {.set_size = 128, .batch = 32}, chip);
  ASSERT_TRUE(fit.fits);
  EXPECT_EQ(fit.batch, 32);
  EXPECT_TRUE(fit.set_in_flash);
  // A request that fits as it is stays as it is.
  fit = FitTrainingMemory(spec, step, {.set_size = 128, .batch = 10}, chip);
  EXPECT_TRUE(fit.requested_fits);
  EXPECT_EQ(fit.batch, 10);
  EXPECT_FALSE(fit.set_in_flash);
  // Nothing fits: no flash, no DRAM.
  chip.flash_bytes = 0;
  chip.dram_bytes = 0;
  fit = FitTrainingMemory(spec, step, {.set_size = 128, .batch = 32}, chip);
  EXPECT_FALSE(fit.fits);
  EXPECT_EQ(fit.batch, 32);
  EXPECT_NE(fit.Summary().find("no batch fits"), std::string::npos) << fit.Summary();
}

// The integer trainer's parameters for `all` (Frontnet's 304,356, every one trained):
// int64 gradients 8 B, int64 Adam m and v 16 B, int32 master + int8 weights 5 B, i.e.
// 8,826,324 B: more than GAP8's 8 MiB DRAM (8,388,608 B) before any activation, and no
// single item fits L2. No batch fits, with the set anywhere.
TEST(MemoryFitTest, FrontnetAllOnTheIntegerTrainerFitsNoBatchOnGap8) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kAll);
  const TrainingMemoryConfig config{
      .set_size = 512, .batch = 32, .activation_precision = Precision::kInt8, .integer_trainer = true};
  const std::vector<MemoryItem> items = TrainingMemoryItems(spec, step, config);
  EXPECT_EQ(items[0].bytes, 304'356 * 8);
  EXPECT_EQ(items[1].bytes, 304'356 * 16);
  EXPECT_EQ(items[2].bytes, 304'356 * 5);
  const MemoryFit fit = FitTrainingMemory(spec, step, config, BuiltinChip("gap8"));
  EXPECT_FALSE(fit.requested_fits);
  EXPECT_FALSE(fit.fits);
}

// `bn` at int8 on GAP8, 512 frames, batch 32: 32 x 149,760 stored values (4.8 MB) and
// the 7.9 MB set cannot share 8 MiB; the fit is a plan that fits, and one frame more
// fits with neither placement.
TEST(MemoryFitTest, FrontnetBnInt8OnGap8PicksAPlanThatFits) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kBatchNormOnly);
  const Chip chip = BuiltinChip("gap8");
  const TrainingMemoryConfig config{
      .set_size = 512, .batch = 32, .activation_precision = Precision::kInt8, .integer_trainer = true};
  const MemoryFit fit = FitTrainingMemory(spec, step, config, chip);
  EXPECT_FALSE(fit.requested_fits);
  ASSERT_TRUE(fit.fits);
  TrainingMemoryConfig chosen = config;
  chosen.batch = fit.batch;
  chosen.set_in_flash = fit.set_in_flash;
  EXPECT_TRUE(PlanTrainingMemory(spec, step, chosen, chip).fits());
  if (fit.batch < 32) {
    for (bool flash : {false, true}) {
      TrainingMemoryConfig more = config;
      more.batch = fit.batch + 1;
      more.set_in_flash = flash;
      EXPECT_FALSE(PlanTrainingMemory(spec, step, more, chip).fits()) << "flash " << flash;
    }
  }
}

TEST(MemoryPlanTest, RejectsBadConfig) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost step = ComputeStepCost(spec, FineTuneMode::kAll);
  EXPECT_THROW(TrainingMemoryItems(spec, step, {.set_size = 0, .batch = 1}), std::invalid_argument);
  EXPECT_THROW(TrainingMemoryItems(spec, step, {.set_size = 1, .batch = 0}), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::gapmodel
