#include "gapmodel/planner.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/nn/model_spec.h"
#include "gapmodel/paper_table2.h"

namespace nanotune::gapmodel {
namespace {

using nn::FineTuneMode;

PlanRequest Gap9Request() {
  PlanRequest r;
  r.spec = nn::FrontnetSpec();
  r.chip = BuiltinChip("gap9");
  r.efficiency = PaperCalibration().model;
  r.methods = {FineTuneMode::kAll, FineTuneMode::kLastLayerOnly};
  r.sizes = {128, 1024};
  r.batches = {1, 32};
  return r;
}

const PlanCandidate* Find(const std::vector<PlanCandidate>& list, FineTuneMode mode, int64_t size, int64_t batch) {
  for (const auto& c : list) {
    if (c.mode == mode && c.size == size && c.batch == batch) return &c;
  }
  return nullptr;
}

TEST(PlannerTest, DropsWhatDoesNotFitAndSaysWhy) {
  const PlanResult result = Plan(Gap9Request());
  EXPECT_EQ(result.ranked.size() + result.dropped.size(), 8u);
  // 1,024 frames x 15,400 bytes = 15.8 MB: the set alone is over the 8 MiB DRAM.
  const PlanCandidate* big = Find(result.dropped, FineTuneMode::kLastLayerOnly, 1024, 1);
  ASSERT_NE(big, nullptr);
  EXPECT_NE(big->dropped_because.find("fine-tune set"), std::string::npos) << big->dropped_because;
  // all at batch 32 keeps 28.5 MB of fp32 activations.
  const PlanCandidate* all32 = Find(result.dropped, FineTuneMode::kAll, 128, 32);
  ASSERT_NE(all32, nullptr);
  EXPECT_NE(all32->dropped_because.find("stored activations"), std::string::npos);
  // all at batch 1 fits; fc 128 is the cheapest and comes first.
  EXPECT_NE(Find(result.ranked, FineTuneMode::kAll, 128, 1), nullptr);
  ASSERT_FALSE(result.ranked.empty());
  EXPECT_EQ(result.ranked[0].mode, FineTuneMode::kLastLayerOnly);
  EXPECT_EQ(result.ranked[0].size, 128);
  for (std::size_t i = 1; i < result.ranked.size(); ++i) {
    EXPECT_LE(result.ranked[i - 1].run.joules, result.ranked[i].run.joules);
  }
}

TEST(PlannerTest, TimeAndEnergyBudgets) {
  PlanRequest r = Gap9Request();
  r.chip.dram_bytes = int64_t{64} << 20;  // room for everything
  r.max_seconds = 20;                     // all x 128 takes ~31 s on GAP9
  PlanResult result = Plan(r);
  const PlanCandidate* all = Find(result.dropped, FineTuneMode::kAll, 128, 1);
  ASSERT_NE(all, nullptr);
  EXPECT_NE(all->dropped_because.find("time"), std::string::npos);
  EXPECT_NE(Find(result.ranked, FineTuneMode::kLastLayerOnly, 128, 32), nullptr);  // ~8 s

  r.max_seconds.reset();
  r.max_joules = 0.1;  // fc x 128 uses ~0.5 J at 66 mW
  result = Plan(r);
  EXPECT_TRUE(result.ranked.empty());
  EXPECT_NE(result.dropped[0].dropped_because.find("energy"), std::string::npos);
}

class ResultsCsvTest : public ::testing::Test {
 protected:
  std::string Write(const std::string& text) {
    path_ = std::filesystem::temp_directory_path() / "nanotune_planner_test_results.csv";
    std::ofstream(path_) << text;
    return path_.string();
  }
  void TearDown() override { std::filesystem::remove(path_); }
  std::filesystem::path path_;
};

TEST_F(ResultsCsvTest, RanksByExpectedMae) {
  const std::string path = Write("subject,method,size,mae\nA,all,128,0.30\nB,all,128,0.34\nA,fc,128,0.45\n");
  const MaeTable table = ReadResultsCsv(path);
  EXPECT_DOUBLE_EQ(table.at({FineTuneMode::kAll, 128}), 0.32);  // mean over subjects
  PlanRequest r = Gap9Request();
  r.expected_mae = table;
  const PlanResult result = Plan(r);
  ASSERT_GE(result.ranked.size(), 2u);
  EXPECT_EQ(result.ranked[0].mode, FineTuneMode::kAll);
  EXPECT_DOUBLE_EQ(*result.ranked[0].expected_mae, 0.32);
  // Candidates without a result come after every candidate with one.
  bool seen_without = false;
  for (const auto& c : result.ranked) {
    if (!c.expected_mae) seen_without = true;
    EXPECT_FALSE(seen_without && c.expected_mae.has_value());
  }
}

TEST_F(ResultsCsvTest, ErrorsNameFileAndLine) {
  auto error_of = [&](const std::string& text) -> std::string {
    try {
      ReadResultsCsv(Write(text));
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(error_of("method,size\nall,128\n").find("no 'mae' column"), std::string::npos);
  EXPECT_NE(error_of("method,size,mae\nall,128,0.3\nall,lots,0.3\n").find("line 3: size 'lots'"),
            std::string::npos);
  EXPECT_NE(error_of("method,size,mae\neverything,128,0.3\n").find("line 2"), std::string::npos);
  EXPECT_NE(error_of("method,size,mae\nall,128,-1\n").find("mae '-1'"), std::string::npos);
}

}  // namespace
}  // namespace nanotune::gapmodel
