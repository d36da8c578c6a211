// Bad input never becomes a silent wrong answer, a crash or lost data (issue 9), end
// to end through the built `nanotune`: bounded flags with plain-number messages,
// strict seeds, memory checked before allocating, outputs that are never inputs,
// early errors, non-finite models refused, and a written model that evaluates to
// what the command reported.
#ifndef ONNX_ML
#define ONNX_ML 1
#endif
#ifndef ONNX_NAMESPACE
#define ONNX_NAMESPACE onnx
#endif

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <onnx/onnx_pb.h>
#include <opencv2/imgcodecs.hpp>

#include "core/data/acquisition.h"
#include "core/data/flight_log.h"
#include "core/nn/onnx_io.h"
#include "core/util/csv.h"
#include "core/sim/simulator.h"
#include "core/train/finetune.h"
#include "test/common/cli_runner.h"

namespace nanotune {
namespace {

namespace fs = std::filesystem;
using testing_cli::RunNanotune;

using testing_cli::kSharedModel;
using testing_cli::ReadFile;

std::string Q(const std::string& path) { return "'" + path + "'"; }

class RobustnessTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    folder_ = new fs::path(fs::temp_directory_path() / ("nanotune_robust_" + std::to_string(::getpid())));
    fs::remove_all(*folder_);
    fs::create_directories(*folder_);
    sim::FlightSpec spec;
    spec.domain = sim::Domain::kField;
    spec.subject = 1;
    spec.duration_s = 40.0;
    spec.rate_hz = 4.0;
    spec.seed = 5;
    data::WriteFlightLog(sim::SimulateFlight(spec), (*folder_ / "flight.lcmlog").string());
  }
  static void TearDownTestSuite() {
    fs::remove_all(*folder_);
    delete folder_;
  }
  void SetUp() override {
    // A missing binary is a failure, never a silent skip (the targets depend on it).
    ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary() << " is not built";
    dir_ = *folder_ / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::create_directories(dir_);
  }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }
  static std::string Flight() { return (*folder_ / "flight.lcmlog").string(); }
  // Runs nanotune; returns its exit status, stdout and stderr in out_ / err_.
  int Run(const std::string& args) {
    const int status = RunNanotune(args, P("stdout"), P("stderr"));
    out_ = ReadFile(P("stdout"));
    err_ = ReadFile(P("stderr"));
    return status;
  }
  std::string Finetune() const {
    return "finetune --model " + Q(kSharedModel) + " --flight " + Q(Flight()) +
           " --method fc --epochs 1 --labels ideal --size 20 --duration 10 --rate 2 --gap 8 --threads 1"
           " --no-check";  // 5 held-back frames would be too little evidence for the check
  }

  static fs::path* folder_;
  fs::path dir_;
  std::string out_, err_;
};
fs::path* RobustnessTest::folder_ = nullptr;

TEST_F(RobustnessTest, NumericFlagsNameTheFlagAndTheRangeInPlainNumbers) {
  struct Case {
    std::string args, flag, range;
  };
  const std::vector<Case> cases = {
      {Finetune() + " --out " + Q(P("m.onnx")) + " --size 0", "--size", "1..1000000"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --epochs -1", "--epochs", "1..100000"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --lr nan", "--lr", "at least 1e-08 and at most 1"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --lr 1e6", "--lr", "at most 1"},
      // > 0 as a double but 0 as a float: it trained nothing and exited 0.
      {Finetune() + " --out " + Q(P("m.onnx")) + " --lr 1e-300", "--lr", "at least 1e-08 and at most 1"},
      {"pretrain --train " + Q(Flight()) + " --val " + Q(Flight()) + " --out " + Q(P("m.onnx")) + " --lr 1e-300",
       "--lr", "at least 1e-08"},
      {"compare --model " + Q(kSharedModel) + " --flight " + Q(Flight()) + " --lr 1e-300", "--lr", "at least 1e-08"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --lambda-sc inf", "--lambda-sc", "at least 0 and at most 1000"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --lambda-sc -1", "--lambda-sc", "at least 0"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --rate 1e9", "--rate", "at most 1000"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --betas 0.9,1", "--betas", "less than 1"},
      {Finetune() + " --out " + Q(P("m.onnx")) + " --threads 65536", "--threads", "1..256"},
      {"evaluate --model " + Q(kSharedModel) + " --flight " + Q(Flight()) + " --threads 0", "--threads", "1..256"},
      {"simulate --duration inf --out " + Q(P("f.lcmlog")), "--duration", "at most 1000000000"},
      {"simulate --seed -1 --out " + Q(P("f.lcmlog")), "--seed", "0..18446744073709551615"},
      {"simulate --seed 18446744073709551616 --out " + Q(P("f.lcmlog")), "--seed", "0..18446744073709551615"},
      {"simulate --seed 1e23 --out " + Q(P("f.lcmlog")), "--seed", "0..18446744073709551615"},
      {"simulate --threads 100000 --out " + Q(P("f.lcmlog")), "--threads", "0..256"},
      {"bench infer --batch 100000", "--batch", "1..65536"},
      {"bench train --frames 2147483647", "--frames", "1..100000000"},
      {"plan --energy nan", "--energy", "greater than 0"},
      {"plan --top -1", "--top", "1..1000000"},
      {"plan --sizes 0", "--sizes", "1..1000000"},
      {"experiment table1 --data . --out . --subjects 1,x", "--subjects", "1..3"},
  };
  for (const Case& c : cases) {
    EXPECT_NE(Run(c.args), 0) << c.args;
    EXPECT_NE(err_.find(c.flag), std::string::npos) << c.args << "\n" << err_;
    EXPECT_NE(err_.find(c.range), std::string::npos) << c.args << "\n" << err_;
    EXPECT_EQ(err_.find("179769313"), std::string::npos) << err_;  // never DBL_MAX in 310 digits
  }
  EXPECT_FALSE(fs::exists(P("f.lcmlog")));
  EXPECT_FALSE(fs::exists(P("m.onnx")));
}

// The same rule in the library, which the daemon's finetune arguments reach.
TEST_F(RobustnessTest, ALearningRateThatIsZeroAsAFloatIsRefusedByTheLibraryToo) {
  train::FineTuneOptions options;
  options.lr = 1e-300;
  ASSERT_EQ(static_cast<float>(options.lr), 0.0f);
  try {
    train::CheckFineTuneOptions(options);
    ADD_FAILURE() << "lr 1e-300 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("1e-300"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("from 1e-8 to 1"), std::string::npos) << e.what();
  }
  options.lr = 1e-8;  // the smallest rate experiment sweep already took
  EXPECT_NO_THROW(train::CheckFineTuneOptions(options));
}

TEST_F(RobustnessTest, RequestsBeyondTheMachinesMemoryFailBeforeAllocatingSayingHowMuch) {
  EXPECT_EQ(Run("simulate --duration 1e8 --out " + Q(P("f.lcmlog"))), 1);
  EXPECT_NE(err_.find("GiB"), std::string::npos) << err_;
  EXPECT_NE(err_.find("this machine has"), std::string::npos) << err_;
  EXPECT_FALSE(fs::exists(P("f.lcmlog")));
  EXPECT_EQ(Run("bench infer --batch 65536 --seconds 0.1"), 1);
  EXPECT_NE(err_.find("would need"), std::string::npos) << err_;
}

TEST_F(RobustnessTest, AnOutputIsNeverAnInputWhateverTheFlags) {
  const std::string flight_before = ReadFile(Flight());
  fs::copy_file(kSharedModel, P("model.onnx"));
  EXPECT_NE(Run(Finetune() + " --out " + Q(Flight()) + " --force"), 0);
  EXPECT_NE(err_.find("is also an input"), std::string::npos) << err_;
  EXPECT_EQ(ReadFile(Flight()), flight_before);
  // Through another spelling of the same path.
  EXPECT_NE(Run(Finetune() + " --out " + Q(Flight() + "/../flight.lcmlog") + " --force"), 0);

  fs::create_directories(dir_ / "frames");
  cv::imwrite(P("frames/a.png"), cv::Mat(96, 160, CV_8UC1, cv::Scalar(90)));
  const std::string image_before = ReadFile(P("frames/a.png"));
  EXPECT_NE(Run("predict --model " + Q(P("model.onnx")) + " --images " + Q(P("frames")) + " --out " +
                Q(P("frames/a.png")) + " --force"),
            0);
  EXPECT_NE(err_.find("is also an input"), std::string::npos) << err_;
  EXPECT_EQ(ReadFile(P("frames/a.png")), image_before);
  EXPECT_NE(Run("predict --model " + Q(P("model.onnx")) + " --images " + Q(P("frames")) + " --out " +
                Q(P("model.onnx")) + " --force"),
            0);
  EXPECT_EQ(ReadFile(P("model.onnx")), ReadFile(kSharedModel));
}

// --force overwrites files, never a device or FIFO node (the rename would replace it;
// as root, /dev/null for the whole machine). The link to /dev/null is made in the test's
// folder: a wrong command replaces that link, never /dev/null itself.
TEST_F(RobustnessTest, AnOutputThatIsNoRegularFileIsRefusedEvenWithForce) {
  ASSERT_EQ(::mkfifo(P("m.fifo").c_str(), 0600), 0);
  fs::create_symlink("/dev/null", P("null.onnx"));
  for (const std::string& out : {P("m.fifo"), P("null.onnx")}) {
    EXPECT_NE(Run(Finetune() + " --out " + Q(out) + " --force"), 0) << out;
    EXPECT_NE(err_.find(out), std::string::npos) << err_;
    EXPECT_NE(err_.find("not a regular file"), std::string::npos) << err_;
    EXPECT_EQ(out_.find("before fine-tuning"), std::string::npos) << out_;
  }
  EXPECT_NE(Run("simulate --duration 2 --out " + Q(P("m.fifo"))), 0);  // it has no --force
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(P("m.fifo"))));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(P("null.onnx"))));
  EXPECT_TRUE(fs::is_character_file("/dev/null"));
}

// `flight frames` on a full disk left a truncated PNG. A file size limit below one
// frame's PNG (`ulimit -f 1`: 1 KiB) makes each write fail as a full disk does, without
// root; SIGXFSZ is ignored so that write() returns EFBIG instead of killing the process.
TEST_F(RobustnessTest, FramesThatCannotBeWrittenLeaveNoPartialFileAndKeepTheOldOnes) {
  const auto run_limited = [&](const std::string& args) {
    std::ostringstream command;
    command << "bash -c \"trap '' XFSZ; ulimit -f 1; exec '" << testing_cli::NanotuneBinary().string() << "' "
            << args << "\" > '" << P("stdout") << "' 2> '" << P("stderr") << "'";
    const int status = std::system(command.str().c_str());
    err_ = ReadFile(P("stderr"));
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  const std::string frames = "flight frames '" + Flight() + "' --out '" + P("frames") + "'";
  EXPECT_NE(run_limited(frames), 0);
  const data::Flight flight = data::ReadFlightLog(Flight()).flight;
  const std::string first = P("frames/" + data::FramePngName(flight.samples.at(0).utime));
  EXPECT_NE(err_.find(first), std::string::npos) << err_;  // the file that failed
  ASSERT_TRUE(fs::is_directory(P("frames")));
  EXPECT_TRUE(fs::is_empty(P("frames")));  // neither a truncated PNG nor a temporary file

  // Frames written before are not replaced by truncated ones on a failed --force.
  ASSERT_EQ(Run(frames), 0) << err_;
  const std::string before = ReadFile(first);
  ASSERT_GT(before.size(), 1024u);  // the limit is below one frame
  EXPECT_NE(run_limited(frames + " --force"), 0);
  EXPECT_EQ(ReadFile(first), before);
  EXPECT_EQ(static_cast<size_t>(std::distance(fs::directory_iterator(P("frames")), fs::directory_iterator())),
            flight.samples.size());
}

TEST_F(RobustnessTest, ErrorsComeBeforeAnyWork) {
  // A missing output folder, or a bad option, fails before the baseline evaluation.
  EXPECT_NE(Run(Finetune() + " --out " + Q(P("no_such_folder/m.onnx"))), 0);
  EXPECT_NE(err_.find("does not exist"), std::string::npos) << err_;
  EXPECT_EQ(out_.find("before fine-tuning"), std::string::npos) << out_;
  EXPECT_NE(Run(Finetune() + " --out " + Q(P("m.onnx")) + " --lambda-sc -1"), 0);
  EXPECT_EQ(out_.find("before fine-tuning"), std::string::npos) << out_;
  EXPECT_NE(Run("simulate --duration 5 --out " + Q(P("no_such_folder/f.lcmlog"))), 0);
  EXPECT_NE(err_.find("does not exist"), std::string::npos) << err_;
  EXPECT_EQ(err_.find("frames/s"), std::string::npos) << err_;  // nothing was rendered
  // A folder that exists but takes no files (procfs refuses even root) fails as early.
  EXPECT_NE(Run(Finetune() + " --out /proc/nanotune_m.onnx"), 0);
  EXPECT_NE(err_.find("--out /proc/nanotune_m.onnx: cannot write"), std::string::npos) << err_;
  EXPECT_EQ(out_.find("before fine-tuning"), std::string::npos) << out_;
}

TEST_F(RobustnessTest, ModelsWithNonFiniteWeightsAreRefusedNamingTheInitializer) {
  onnx::ModelProto proto;
  {
    std::ifstream in(kSharedModel, std::ios::binary);
    ASSERT_TRUE(proto.ParseFromIstream(&in));
  }
  for (auto& tensor : *proto.mutable_graph()->mutable_initializer()) {
    if (tensor.name() != "features.0.weight") continue;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(tensor.mutable_raw_data()->data(), &nan, sizeof nan);
  }
  {
    std::ofstream out(P("nan.onnx"), std::ios::binary);
    ASSERT_TRUE(proto.SerializeToOstream(&out));
  }
  EXPECT_EQ(Run("evaluate --json --model " + Q(P("nan.onnx")) + " --flight " + Q(Flight())), 1);
  EXPECT_NE(err_.find("features.0.weight"), std::string::npos) << err_;
  EXPECT_EQ(out_.find("mae"), std::string::npos) << out_;
  EXPECT_NE(Run(Finetune() + " --model " + Q(P("nan.onnx")) + " --out " + Q(P("m.onnx"))), 0);
  EXPECT_FALSE(fs::exists(P("m.onnx")));
}

TEST_F(RobustnessTest, PredictQuotesFileNamesInItsCsv) {
  fs::create_directories(dir_ / "frames");
  const std::string odd = "a,\"b\".png";
  cv::imwrite(P("frames/" + odd), cv::Mat(96, 160, CV_8UC1, cv::Scalar(120)));
  cv::imwrite(P("frames/plain.png"), cv::Mat(96, 160, CV_8UC1, cv::Scalar(60)));
  ASSERT_EQ(Run("predict --model " + Q(kSharedModel) + " --images " + Q(P("frames")) + " --out " + Q(P("p.csv"))), 0)
      << err_;
  const CsvTable table = ReadCsv(P("p.csv"));
  ASSERT_EQ(table.rows.size(), 2u);
  EXPECT_EQ(table.dropped_lines, 0);
  EXPECT_EQ(table.rows[0][0], odd);
  EXPECT_EQ(table.rows[1][0], "plain.png");
  for (const auto& row : table.rows) EXPECT_TRUE(std::isfinite(std::stod(row[1])));
  // No temporary file is left beside the output.
  int files = 0;
  for (const auto& entry : fs::directory_iterator(dir_)) files += entry.is_regular_file();
  EXPECT_EQ(files, 3);  // p.csv, stdout, stderr
}

TEST_F(RobustnessTest, JsonOfANonUtf8FileNameIsPrintedNotThrown) {
  const std::string name = P("flight-\xff\xfe.lcmlog");
  fs::copy_file(Flight(), name);
  ASSERT_EQ(Run("flight info --json " + Q(name)), 0) << err_;
  EXPECT_TRUE(nlohmann::json::accept(out_)) << out_;
  ASSERT_EQ(Run("evaluate --json --threads 1 --model " + Q(kSharedModel) + " --flight " + Q(name)), 0) << err_;
  const auto eval = nlohmann::json::parse(out_);
  EXPECT_NE(eval["flight"].get<std::string>().find("\xEF\xBF\xBD"), std::string::npos);  // U+FFFD
}

// The model finetune writes loads back and evaluates, on the test part it reported
// on, to the MAE it printed.
TEST_F(RobustnessTest, TheWrittenModelEvaluatesToWhatFinetuneReported) {
  ASSERT_EQ(Run(Finetune() + " --seed 3 --out " + Q(P("m.onnx"))), 0) << err_;
  std::smatch match;
  ASSERT_TRUE(std::regex_search(out_, match, std::regex("after fine-tuning +MAE ([0-9.]+)"))) << out_;
  const double printed = std::stod(match[1]);
  const data::Flight flight = data::ReadFlightLog(Flight()).flight;
  const data::AcquisitionOptions acquisition{.duration_s = 10, .rate_hz = 2, .size = 20, .gap_frames = 8,
                                             .folds = 3, .seed = 3};
  const data::FineTuneSplit split = data::AcquireFineTuneFolds(flight, acquisition).at(0);
  nn::Network network(nn::ImportOnnx(P("m.onnx")));
  const double mae = train::Evaluate(network, flight, split.test).mean_mae;
  EXPECT_NEAR(mae, printed, 0.0005 + 1e-9);
  // and it differs from the start model's (the fine-tuning did something).
  nn::Network start(nn::ImportOnnx(kSharedModel));
  EXPECT_NE(train::Evaluate(start, flight, split.test).mean_mae, mae);
}

TEST_F(RobustnessTest, FinetuneTakesThePyTorchOptimizerOptionsAndAFixedSegment) {
  ASSERT_EQ(Run(Finetune() + " --optimizer adam --betas 0.8,0.99 --eps 1e-7 --segment-start 12 --out " +
                Q(P("adam.onnx"))),
            0)
      << err_;
  EXPECT_NE(out_.find("from [12, "), std::string::npos) << out_;
  ASSERT_EQ(Run(Finetune() + " --optimizer sgd --lr 0.001 --momentum 0.9 --segment-start 12 --out " +
                Q(P("sgd.onnx"))),
            0)
      << err_;
  EXPECT_NE(ReadFile(P("adam.onnx")), ReadFile(P("sgd.onnx")));  // the optimizer was used
  EXPECT_NE(Run(Finetune() + " --betas 0.9 --out " + Q(P("x.onnx"))), 0);  // two values needed
  EXPECT_NE(Run(Finetune() + " --optimizer rmsprop --out " + Q(P("x.onnx"))), 0);
  EXPECT_NE(err_.find("rmsprop"), std::string::npos) << err_;
}

TEST_F(RobustnessTest, BenchmarksNameThemselvesWithOneKey) {
  ASSERT_EQ(Run("bench infer --seconds 0.05 --threads 1"), 0) << err_;
  EXPECT_EQ(nlohmann::json::parse(out_)["benchmark"], "infer");
  ASSERT_EQ(Run("bench train --frames 8 --batch 8 --epochs 1 --threads 1 --method fc"), 0) << err_;
  EXPECT_EQ(nlohmann::json::parse(out_)["benchmark"], "train");
  ASSERT_EQ(Run("bench simulate --frames 2 --threads 1"), 0) << err_;
  EXPECT_EQ(nlohmann::json::parse(out_)["benchmark"], "simulate");
}

}  // namespace
}  // namespace nanotune
