#include "gapmodel/planner.h"

#include <unistd.h>

#include <algorithm>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <utility>

#include <gtest/gtest.h>

#include "core/data/flight_log.h"
#include "core/experiments/results.h"
#include "core/experiments/runner.h"
#include "core/nn/model_spec.h"
#include "core/nn/onnx_io.h"
#include "core/util/csv.h"
#include "gapmodel/paper_table2.h"
#include "test/common/synthetic_flight_util.h"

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
  PlanRequest request = Gap9Request();
  request.chip.flash_bytes = 0;  // no flash to stream the set from
  const PlanResult result = Plan(request);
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

TEST(PlannerTest, StreamsASetTooLargeForDramFromFlash) {
  const PlanResult result = Plan(Gap9Request());  // 64 MiB of flash
  const PlanCandidate* big = Find(result.ranked, FineTuneMode::kLastLayerOnly, 1024, 1);
  ASSERT_NE(big, nullptr);  // 15.8 MB fits the flash
  EXPECT_TRUE(big->set_in_flash);
  EXPECT_EQ(big->memory.used[static_cast<int>(MemoryLevel::kFlash)], 1024 * 15'400);
  const PlanCandidate* small = Find(result.ranked, FineTuneMode::kLastLayerOnly, 128, 1);
  ASSERT_NE(small, nullptr);
  EXPECT_FALSE(small->set_in_flash);  // DRAM first when it fits
}

// `cost`, `compare` and `demo` print EstimateFittedRun; `plan` over every batch up to the
// requested one ranks the same largest batch, with the same set placement and time.
TEST(PlannerTest, AgreesWithTheFittedRunOnGap8Int8) {  // bn: `all` fits no batch there
  PlanRequest request;
  request.spec = nn::FrontnetSpec();
  request.chip = WithInt8Kernels(BuiltinChip("gap8"));
  request.efficiency = PaperCalibration().model;
  request.activation_precision = Precision::kInt8;
  request.methods = {FineTuneMode::kBatchNormOnly};
  request.sizes = {512};
  for (int64_t b = 1; b <= 32; ++b) request.batches.push_back(b);
  const PlanResult result = Plan(request);
  const StepCost step = ComputeStepCost(request.spec, FineTuneMode::kBatchNormOnly);
  const FittedRun fitted =
      EstimateFittedRun(request.spec, step, 512, request.epochs, 32, Precision::kInt8, request.chip, request.efficiency);
  ASSERT_TRUE(fitted.memory.fits);
  EXPECT_FALSE(fitted.memory.requested_fits);  // 4.8 MB of activations + the 7.9 MB set in 8 MiB
  int64_t largest = 0;
  for (const PlanCandidate& c : result.ranked) largest = std::max(largest, c.batch);
  EXPECT_EQ(largest, fitted.memory.batch);
  const PlanCandidate* same = Find(result.ranked, FineTuneMode::kBatchNormOnly, 512, fitted.memory.batch);
  ASSERT_NE(same, nullptr);
  EXPECT_EQ(same->set_in_flash, fitted.memory.set_in_flash);
  EXPECT_DOUBLE_EQ(same->run.seconds, fitted.run.seconds);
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
    // One file per process: ctest runs this fixture's tests two at a time.
    path_ = std::filesystem::temp_directory_path() /
            ("nanotune_planner_test_results_" + std::to_string(getpid()) + ".csv");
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

// The results.csv that `nanotune experiment` writes, made here on a tiny benchmark: a
// baseline (method none), ideal and sc-perfect fine-tuning of `all` and ideal `bias`
// on 8 frames, a t32+sc setting that the 8 frames cannot hold (a skipped row whose
// note has commas and quotes), each evaluated on both subjects.
TEST(ResultsCsvFromExperimentTest, ReadsTheExperimentsOwnFileAndKeepsLabelSetupsApart) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("nanotune_planner_experiment_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "data");
  for (int subject : {1, 2}) {
    data::Flight flight = train::SyntheticFlight(120 + 8 * subject);
    flight.name = "field_subject" + std::to_string(subject);
    data::WriteFlightLog(flight, experiments::SubjectFlightPath((dir / "data").string(), subject));
  }
  nn::ExportOnnx(nn::InitModel(nn::FrontnetSpec(), 7), (dir / "model.onnx").string());
  experiments::RunnerOptions options;
  options.data_dir = (dir / "data").string();
  options.out_dir = (dir / "out").string();
  options.model_path = (dir / "model.onnx").string();
  options.subjects = {1, 2};
  options.protocol = {.segment_s = 8.0, .gap_frames = 4, .folds = 1, .max_finetune_fraction = 0.75};
  options.threads = 1;
  std::ostringstream log;
  options.log = &log;
  experiments::Experiment e;
  e.kind = experiments::ExperimentKind::kTable1;
  e.cross_subject = true;
  e.grid.push_back(experiments::Baseline());
  experiments::RunSettings s;
  s.size = s.set_size = 8;
  s.rate_hz = 1.0;
  s.epochs = 1;
  for (auto [method, labels] : {std::pair{FineTuneMode::kAll, data::LabelSetup::kIdeal},
                                std::pair{FineTuneMode::kAll, data::LabelSetup::kScPerfect},
                                std::pair{FineTuneMode::kBiasOnly, data::LabelSetup::kIdeal},
                                std::pair{FineTuneMode::kAll, data::LabelSetup::kT32Sc}}) {
    s.method = method;
    s.labels = labels;
    e.grid.push_back(s);
  }
  const std::string path = experiments::RunExperiment(e, options).results_csv;

  // The expected values, from the file by hand: the mean MAE of the ok rows of a
  // method and label setup tested on the fine-tuning subject.
  const CsvTable table = ReadCsv(path);
  auto expected = [&](const std::string& method, const std::string& labels, bool own_subject_only) {
    double sum = 0;
    int n = 0;
    for (const auto& row : table.rows) {
      if (row[table.Column("method")] != method || row[table.Column("labels")] != labels) continue;
      if (row[table.Column("status")] != "ok") continue;
      if (own_subject_only && row[table.Column("subject")] != row[table.Column("test_subject")]) continue;
      sum += std::stod(row[table.Column("mae")]);
      ++n;
    }
    EXPECT_GT(n, 0) << method << " " << labels;
    return sum / n;
  };
  int skipped = 0;
  for (const auto& row : table.rows) skipped += row[table.Column("status")] == "skipped";
  ASSERT_GT(skipped, 0) << "the file should hold a skipped row (with a quoted note)";

  const MaeTable ideal = ReadResultsCsv(path);
  ASSERT_EQ(ideal.size(), 2u);  // (all, 8) and (bias, 8): no baseline, no sc-perfect
  EXPECT_DOUBLE_EQ(ideal.at({FineTuneMode::kAll, 8}), expected("all", "ideal", true));
  EXPECT_DOUBLE_EQ(ideal.at({FineTuneMode::kBiasOnly, 8}), expected("bias", "ideal", true));
  // The other subject's evaluations and the sc-perfect runs would change it.
  EXPECT_NE(ideal.at({FineTuneMode::kAll, 8}), expected("all", "ideal", false));
  const MaeTable sc = ReadResultsCsv(path, "sc-perfect");
  ASSERT_EQ(sc.size(), 1u);
  EXPECT_DOUBLE_EQ(sc.at({FineTuneMode::kAll, 8}), expected("all", "sc-perfect", true));
  EXPECT_NE(sc.at({FineTuneMode::kAll, 8}), ideal.at({FineTuneMode::kAll, 8}));
  try {
    ReadResultsCsv(path, "sc-noisy");
    FAIL();
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("it has: ideal, sc-perfect"), std::string::npos) << error.what();
  }
  fs::remove_all(dir);
}

TEST_F(ResultsCsvTest, QuotedFieldsAreOneField) {
  // A note with a comma and a quote, as the CSV writer quotes it.
  const MaeTable table = ReadResultsCsv(Write("method,note,size,mae\nall,\"a, \"\"b\"\"\",128,0.30\n"));
  EXPECT_DOUBLE_EQ(table.at({FineTuneMode::kAll, 128}), 0.30);
}

}  // namespace
}  // namespace nanotune::gapmodel
