#include "core/experiments/summary.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <unistd.h>

namespace nanotune::experiments {
namespace {

namespace fs = std::filesystem;

RunRow Row(const RunSettings& settings, int fold, int subject, int test_subject, double mae, double r2) {
  RunRow row;
  row.settings = settings;
  row.context.experiment = "table1";
  row.context.model = "m.onnx";
  row.context.fold = fold;
  row.context.subject = subject;
  row.test_subject = test_subject;
  row.mae = {mae, mae, mae, mae};
  row.mean_mae = mae;
  row.r2 = {r2, r2, r2, r2};
  row.mean_r2 = r2;
  return row;
}

TEST(SummaryTest, MeansAndIntervalsOverRunsWithEnvironmentAveragedPerRun) {
  const Experiment e = MakeExperiment(ExperimentKind::kTable1);
  const RunSettings baseline = e.grid[0];
  const RunSettings tuned = e.grid[1];
  std::vector<RunRow> rows = {
      Row(baseline, 0, 1, 1, 0.6, -0.5),
      Row(baseline, 0, 2, 2, 0.5, -0.3),
      // Run (fold 0, subject 1): on itself 0.2; on the others 0.4 and 0.6 (mean 0.5).
      Row(tuned, 0, 1, 1, 0.2, 0.6), Row(tuned, 0, 1, 2, 0.4, 0.2), Row(tuned, 0, 1, 3, 0.6, 0.0),
      // Run (fold 0, subject 2): on itself 0.4; on the others 0.3 and 0.5 (mean 0.4).
      Row(tuned, 0, 2, 2, 0.4, 0.4), Row(tuned, 0, 2, 1, 0.3, 0.1), Row(tuned, 0, 2, 3, 0.5, 0.1),
  };
  rows.push_back(Row(tuned, 0, 2, 2, 0.4, 0.4));  // a repeated row counts once
  const std::vector<GroupSummary> groups = Summarize(e, rows);
  ASSERT_EQ(groups.size(), 3u);
  EXPECT_FALSE(groups[0].settings.finetune);
  EXPECT_EQ(groups[0].runs, 2);
  EXPECT_NEAR(groups[0].mae.mean, 0.55, 1e-12);
  // Two runs: half width = t(0.975, 1) * sd / sqrt(2), sd of {a, b} = |a - b| / sqrt(2).
  const double t1 = 12.706205;
  EXPECT_NEAR(groups[0].mae.half_width, t1 * 0.05, 1e-5);
  const GroupSummary& subject = groups[1];
  const GroupSummary& environment = groups[2];
  EXPECT_EQ(subject.evaluated_on, "subject");
  EXPECT_EQ(subject.runs, 2);
  EXPECT_NEAR(subject.mae.mean, 0.3, 1e-12);
  EXPECT_NEAR(subject.mae.half_width, t1 * 0.1, 1e-5);
  EXPECT_EQ(environment.evaluated_on, "environment");
  EXPECT_EQ(environment.runs, 2);
  EXPECT_NEAR(environment.mae.mean, 0.45, 1e-12);  // runs 0.5 and 0.4
  EXPECT_NEAR(environment.r2.mean, 0.1, 1e-12);    // runs 0.1 and 0.1
}

TEST(SummaryTest, SkippedAndDegenerateRunsAreCounted) {
  GridOptions quick;
  quick.quick = true;
  const Experiment e = MakeExperiment(ExperimentKind::kLosses, quick);
  RunSettings unknown;
  unknown.labels = data::LabelSetup::kScUnknown;
  unknown.dt_s = 2.0;
  RunRow degenerate = Row(unknown, 0, 1, 1, 0.7, 0.0);
  degenerate.degenerate = true;
  RunRow healthy = Row(unknown, 0, 2, 2, 0.5, 0.2);
  RunRow skipped = Row(unknown, 0, 3, 3, std::nan(""), std::nan(""));
  skipped.status = "skipped";
  skipped.note = "too few still frames";
  const std::vector<GroupSummary> groups = Summarize(e, {degenerate, healthy, skipped});
  ASSERT_EQ(groups.size(), 1u);
  EXPECT_EQ(groups[0].runs, 2);
  EXPECT_EQ(groups[0].skipped_runs, 1);
  EXPECT_EQ(groups[0].degenerate_runs, 1);
  EXPECT_NEAR(groups[0].mae.mean, 0.6, 1e-12);
  ASSERT_EQ(groups[0].skip_reasons.size(), 1u);

  const fs::path dir = fs::temp_directory_path() / ("nanotune_summary_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ostringstream log;
  WriteSummaries(e, {degenerate, healthy, skipped}, dir.string(), log);
  std::ifstream md(dir / "summary.md");
  std::stringstream text;
  text << md.rdbuf();
  EXPECT_NE(text.str().find("degenerate 1/2"), std::string::npos) << text.str();
  EXPECT_NE(text.str().find("too few still frames"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir / "summary.csv"));
  EXPECT_TRUE(fs::exists(dir / "losses.png"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace nanotune::experiments
