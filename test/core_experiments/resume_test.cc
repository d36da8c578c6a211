// The runner on a tiny synthetic benchmark: two 30 s flights, a randomly initialised
// Frontnet, 1 epoch on 8 frames -- seconds, not minutes.
#include "core/experiments/runner.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "core/data/flight_log.h"
#include "core/experiments/results.h"
#include "core/nn/model_spec.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/util/csv.h"
#include "test/common/synthetic_flight_util.h"

namespace nanotune::experiments {
namespace {

namespace fs = std::filesystem;

class RunnerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("nanotune_runner_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "data");
    for (int subject : {1, 2}) {
      data::Flight flight = train::SyntheticFlight(120 + 8 * subject);  // ~30 s at 4 Hz
      flight.name = "field_subject" + std::to_string(subject);
      data::WriteFlightLog(flight, SubjectFlightPath((dir_ / "data").string(), subject));
    }
    nn::ExportOnnx(nn::InitModel(nn::FrontnetSpec(), 7), (dir_ / "model.onnx").string());
    options_.data_dir = (dir_ / "data").string();
    options_.out_dir = (dir_ / "out").string();
    options_.model_path = (dir_ / "model.onnx").string();
    options_.subjects = {1, 2};
    options_.protocol = {.segment_s = 8.0, .gap_frames = 4, .folds = 1, .max_finetune_fraction = 0.75};
    options_.threads = 1;
    options_.log = &log_;
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Baseline; t32+sc, which needs 32 still frames that an 8-frame set cannot have
  // (skipped when run); and ideal fine-tuning on 8 frames at 1 Hz for `epochs`, last, so
  // that the last row of results.csv is a trained run.
  static Experiment TinyExperiment(bool cross_subject, int epochs = 1) {
    Experiment e;
    e.kind = cross_subject ? ExperimentKind::kTable1 : ExperimentKind::kMethods;
    e.title = "tiny";
    e.cross_subject = cross_subject;
    e.grid.push_back(Baseline());
    RunSettings ideal;
    ideal.size = ideal.set_size = 8;
    ideal.rate_hz = 1.0;
    ideal.epochs = epochs;
    RunSettings ssl = ideal;
    ssl.labels = data::LabelSetup::kT32Sc;
    e.grid.push_back(ssl);
    e.grid.push_back(ideal);
    return e;
  }

  std::string ResultsText(const char* experiment = "methods") const { return ReadText(dir_ / "out" / experiment / "results.csv"); }

  static std::string ReadText(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    std::stringstream buffer;
    buffer << in.rdbuf();
    return buffer.str();
  }

  fs::path dir_;
  RunnerOptions options_;
  std::ostringstream log_;
};

TEST_F(RunnerTest, SecondInvocationSkipsCompletedRunsAndRepeatsACutShortOne) {
  const Experiment e = TinyExperiment(false);
  const RunnerReport first = RunExperiment(e, options_);
  EXPECT_EQ(first.planned, 3 * 2);  // 3 settings x 2 subjects x 1 fold
  EXPECT_EQ(first.executed, 6);
  EXPECT_EQ(first.reused, 0);
  EXPECT_EQ(first.skipped, 2) << log_.str();  // t32+sc on each subject
  const fs::path out = dir_ / "out" / "methods";
  for (const char* file : {"results.csv", "summary.csv", "summary.md", "methods.png"}) {
    EXPECT_TRUE(fs::exists(out / file)) << file;
  }
  const CsvTable table = ReadCsv((out / "results.csv").string());
  ASSERT_EQ(table.rows.size(), 6u);
  const RunRow tuned = FromCsv(table, table.rows[2]);
  EXPECT_TRUE(tuned.ok());
  EXPECT_EQ(tuned.finetune_frames, 8);
  EXPECT_GT(tuned.mean_mae, 0.0);
  const RunRow skipped = FromCsv(table, table.rows[1]);
  EXPECT_EQ(skipped.status, "skipped");
  EXPECT_FALSE(skipped.note.empty());

  log_.str("");
  const RunnerReport second = RunExperiment(e, options_);
  EXPECT_EQ(second.executed, 0);
  EXPECT_EQ(second.reused, 6);
  EXPECT_NE(log_.str().find("reusing 6"), std::string::npos) << log_.str();
  EXPECT_EQ(ReadCsv((out / "results.csv").string()).rows.size(), 6u);

  // An interrupted write: the last row (subject 2's ideal run) cut in half. Exactly that
  // run is repeated, and gives the same bytes (deterministic by seed).
  const std::string text = ResultsText();
  const RunRow last = FromCsv(table, table.rows.back());
  ASSERT_TRUE(last.ok()) << "the last row must be a trained run for this check to mean anything";
  ASSERT_EQ(last.settings.labels, data::LabelSetup::kIdeal);
  ASSERT_GT(last.finetune_frames, 0);
  const size_t last_line = text.rfind('\n', text.size() - 2) + 1;
  {
    std::ofstream cut(out / "results.csv", std::ios::trunc | std::ios::binary);
    cut << text.substr(0, last_line + (text.size() - last_line) / 2);
  }
  const RunnerReport third = RunExperiment(e, options_);
  EXPECT_EQ(third.executed, 1);
  EXPECT_EQ(third.reused, 5);
  EXPECT_EQ(ResultsText(), text);  // every metric of the repeated run, to the last digit
  const CsvTable again = ReadCsv((out / "results.csv").string());
  EXPECT_EQ(again.dropped_lines, 0);
  EXPECT_DOUBLE_EQ(FromCsv(again, again.rows.back()).mean_mae, last.mean_mae);

  // Another epoch count is another fine-tuning run; the baselines (no epochs) are reused.
  const RunnerReport other = RunExperiment(TinyExperiment(false, 2), options_);
  EXPECT_EQ(other.reused, 2);
  EXPECT_EQ(other.executed, 4);
}

// results.csv is checked row by row when it is read, before any run, rewrite or
// summary. An "ok" row with mae=nan was reused and failed only at the summary (leaving
// the old summary.md and figure beside a new summary.csv); a damaged row in the middle
// was dropped when the file was rewritten; a folder in its place was "an older
// version's file?".
TEST_F(RunnerTest, ResumeRefusesADamagedResultsRowNamingItAndChangesNothing) {
  const Experiment e = TinyExperiment(false);
  RunExperiment(e, options_);
  const fs::path out = dir_ / "out" / "methods";
  const fs::path results = out / "results.csv";
  const CsvTable table = ReadCsv(results.string());
  ASSERT_EQ(table.rows.size(), 6u);
  ASSERT_TRUE(FromCsv(table, table.rows[2]).ok());  // subject 1's trained run: data row 3, line 4
  const std::vector<std::string> kept = {"summary.md", "summary.csv", "methods.png"};
  std::vector<std::string> before;
  for (const std::string& file : kept) before.push_back(ReadText(out / file));

  const auto text_of = [&](const std::vector<CsvRow>& rows) {
    std::string text = CsvLine(table.header);
    for (const CsvRow& row : rows) text += CsvLine(row);
    return text;
  };
  const auto expect_refused = [&](const std::vector<std::string>& words) {
    const std::string results_before = fs::is_regular_file(results) ? ReadText(results) : "";
    try {
      RunExperiment(e, options_);
      ADD_FAILURE() << "resumed over a damaged results.csv";
    } catch (const std::runtime_error& error) {
      for (const std::string& word : words) EXPECT_NE(std::string(error.what()).find(word), std::string::npos) << error.what();
      EXPECT_EQ(std::string(error.what()).find("older version"), std::string::npos) << error.what();
    }
    if (fs::is_regular_file(results)) {
      EXPECT_EQ(ReadText(results), results_before);  // not rewritten
    }
    for (size_t k = 0; k < kept.size(); ++k) EXPECT_EQ(ReadText(out / kept[k]), before[k]) << kept[k];
  };

  std::vector<CsvRow> rows = table.rows;
  rows[2][table.Column("mae")] = "nan";
  { std::ofstream(results, std::ios::binary | std::ios::trunc) << text_of(rows); }
  expect_refused({results.string(), "row 3 (line 4)", "mae", "nan"});

  rows = table.rows;
  rows[1].pop_back();  // one field short, in the middle of the file, line complete
  { std::ofstream(results, std::ios::binary | std::ios::trunc) << text_of(rows); }
  expect_refused({"row 2 (line 3)", "fields"});

  fs::remove(results);
  fs::create_directory(results);
  expect_refused({results.string(), "not a regular file"});
  EXPECT_TRUE(fs::is_directory(results));
}

TEST_F(RunnerTest, ResumeIsKeyedOnContentsNotNames) {
  const Experiment e = TinyExperiment(false);
  ASSERT_EQ(RunExperiment(e, options_).executed, 6);

  // Another model under the same file name: every run is stale.
  nn::ExportOnnx(nn::InitModel(nn::FrontnetSpec(), 8), options_.model_path);
  const RunnerReport new_model = RunExperiment(e, options_);
  EXPECT_EQ(new_model.reused, 0);
  EXPECT_EQ(new_model.executed, 6);

  // Subject 2's flight replaced under the same name: its 3 runs are stale, subject 1's
  // (which never read that flight) are not.
  data::Flight flight = train::SyntheticFlight(140);
  flight.name = "field_subject2";
  fs::remove(SubjectFlightPath(options_.data_dir, 2));
  data::WriteFlightLog(flight, SubjectFlightPath(options_.data_dir, 2));
  const RunnerReport new_flight = RunExperiment(e, options_);
  EXPECT_EQ(new_flight.reused, 3);
  EXPECT_EQ(new_flight.executed, 3);

  // More folds move every fold's segment: nothing is reused.
  options_.protocol.folds = 2;
  EXPECT_EQ(RunExperiment(e, options_).reused, 0);

  // The first model back: its rows (kept in the file) are found again by content.
  options_.protocol.folds = 1;
  nn::ExportOnnx(nn::InitModel(nn::FrontnetSpec(), 7), options_.model_path);
  data::Flight original = train::SyntheticFlight(120 + 8 * 2);
  original.name = "field_subject2";
  fs::remove(SubjectFlightPath(options_.data_dir, 2));
  data::WriteFlightLog(original, SubjectFlightPath(options_.data_dir, 2));
  EXPECT_EQ(RunExperiment(e, options_).reused, 6);
}

TEST_F(RunnerTest, SameInputsGiveTheSameBytesAndEachSeedIsIndependent) {
  const Experiment e = TinyExperiment(false);
  RunExperiment(e, options_);
  const std::string first = ResultsText();
  EXPECT_EQ(first.find("seconds"), std::string::npos);  // no wall-clock column
  fs::remove_all(dir_ / "out");
  RunExperiment(e, options_);
  EXPECT_EQ(ResultsText(), first);
  EXPECT_EQ(ReadText(dir_ / "out" / "methods" / "summary.csv").empty(), false);

  // A seed sweep: seed 0's rows are those of the seed-0 run above (byte for byte), and
  // seed 1 draws other folds.
  fs::remove_all(dir_ / "out");
  options_.seeds = {0, 1};
  const RunnerReport sweep = RunExperiment(e, options_);
  EXPECT_EQ(sweep.planned, 12);
  const std::string both = ResultsText();
  EXPECT_EQ(both.substr(0, first.size()), first);
  const CsvTable table = ParseCsv(both);
  ASSERT_EQ(table.rows.size(), 12u);
  const RunRow seed1 = FromCsv(table, table.rows[6]);
  EXPECT_EQ(seed1.context.seed, 1u);
  const RunRow seed0 = FromCsv(table, table.rows[0]);
  EXPECT_NE(seed1.mean_mae, seed0.mean_mae);  // another fold of the same baseline model
}

TEST_F(RunnerTest, CrossSubjectRunsEvaluateOnEverySubject) {
  const RunnerReport report = RunExperiment(TinyExperiment(true), options_);
  EXPECT_EQ(report.planned, 6);
  const CsvTable table = ReadCsv(report.results_csv);
  // Fine-tuning runs (2 settings x 2 subjects) on both subjects; the baselines (one
  // model for everyone) on their own subject only: 4 x 2 + 2 rows.
  EXPECT_EQ(table.rows.size(), 10u);
  int off_diagonal = 0;
  for (const auto& fields : table.rows) {
    const RunRow row = FromCsv(table, fields);
    off_diagonal += row.test_subject != row.context.subject;
  }
  EXPECT_EQ(off_diagonal, 4);
  EXPECT_TRUE(fs::exists(dir_ / "out" / "table1" / "r2_matrix.png"));
}

// A stand-in for a plugged-in target (apps plug in quant/'s int8 path): the float path
// under another name, recording what the runner hands it.
struct ProbeLog {
  int made = 0, fine_tuned = 0;
  std::vector<size_t> calibration_sizes;
};

class ProbeRunModel : public RunModel {
 public:
  ProbeRunModel(const nn::Model& start, ProbeLog& log) : network_(start), log_(log) { network_.set_threads(1); }
  void FineTune(const data::Flight& flight, std::span<const int> frames, const train::FineTuneOptions& options) override {
    ++log_.fine_tuned;
    train::FineTune(network_, flight, frames, options);
  }
  train::Evaluation Evaluate(const data::Flight& flight, std::span<const int> frames) override {
    return train::EvaluateModel(network_, flight, frames);
  }

 private:
  nn::Network network_;
  ProbeLog& log_;
};

TEST_F(RunnerTest, APluggedInPrecisionRunsEveryRunInItsOwnFolderAndKeys) {
  const Experiment e = TinyExperiment(false);
  RunExperiment(e, options_);
  ProbeLog probe;
  options_.precision.name = "probe";
  options_.precision.make = [&probe](const nn::Model& start, const data::Flight&, std::span<const int> calibration,
                                     int) -> std::unique_ptr<RunModel> {
    ++probe.made;
    probe.calibration_sizes.push_back(calibration.size());
    return std::make_unique<ProbeRunModel>(start, probe);
  };
  const RunnerReport report = RunExperiment(e, options_);
  EXPECT_EQ(report.reused, 0);  // the fp32 rows are not its rows
  EXPECT_EQ(report.results_csv, (dir_ / "out" / "methods-probe" / "results.csv").string());
  // Per subject: a model for each of the three settings, in grid order: the baseline
  // (calibrated on its segment: 8 s at 4 Hz), t32+sc (whose fine-tune refuses its set:
  // a skipped row) and ideal (calibrated on its 8 frames).
  EXPECT_EQ(probe.made, 6);
  EXPECT_EQ(probe.fine_tuned, 4);
  ASSERT_EQ(probe.calibration_sizes.size(), 6u);
  EXPECT_EQ(probe.calibration_sizes[0], 32u);
  EXPECT_EQ(probe.calibration_sizes[2], 8u);

  // The same arithmetic gives the same numbers: every column but the inputs digest.
  const CsvTable fp32 = ParseCsv(ResultsText());
  const CsvTable plugged = ParseCsv(ResultsText("methods-probe"));
  ASSERT_EQ(plugged.rows.size(), fp32.rows.size());
  const int inputs = fp32.Column("inputs");
  for (size_t r = 0; r < fp32.rows.size(); ++r) {
    for (size_t c = 0; c < fp32.header.size(); ++c) {
      if (static_cast<int>(c) == inputs) {
        EXPECT_NE(plugged.rows[r][c], fp32.rows[r][c]);
      } else {
        EXPECT_EQ(plugged.rows[r][c], fp32.rows[r][c]) << "row " << r << " column " << fp32.header[c];
      }
    }
  }
  EXPECT_EQ(RunExperiment(e, options_).reused, 6);  // and it resumes
}

TEST_F(RunnerTest, MissingDataFailsBeforeAnyWorkNamingTheFile) {
  options_.subjects = {1, 2, 3};
  try {
    RunExperiment(TinyExperiment(false), options_);
    FAIL();
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("field_subject3.lcmlog"), std::string::npos) << error.what();
  }
  EXPECT_FALSE(fs::exists(dir_ / "out"));
  options_.subjects = {1};
  options_.model_path = (dir_ / "nope.onnx").string();
  EXPECT_THROW(RunExperiment(TinyExperiment(false), options_), std::invalid_argument);
}

// --flights sim2real reads DATA/sim2real_subject<N>.lcmlog, the preset's other flights.
TEST_F(RunnerTest, TheSim2RealFlightsAreFoundByTheirNames) {
  options_.flights = "sim2real";
  try {
    CheckInputs(options_);
    FAIL() << "there are no sim2real flights yet";
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("sim2real_subject1.lcmlog"), std::string::npos) << error.what();
  }
  for (int subject : {1, 2}) {
    fs::copy_file(SubjectFlightPath(options_.data_dir, subject),
                  SubjectFlightPath(options_.data_dir, subject, "sim2real"));
  }
  EXPECT_NO_THROW(CheckInputs(options_));
  options_.flights = "real";
  EXPECT_THROW(CheckInputs(options_), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::experiments
