// The `nanotune` command line end to end: predict, info, evaluate, finetune and cost,
// through the built executable, on inputs whose answers are known independently.
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/data/flight_log.h"
#include "core/sim/simulator.h"
#include "test/common/cli_runner.h"

namespace nanotune {
namespace {

namespace fs = std::filesystem;
using testing_cli::RunNanotune;

using testing_cli::kSharedModel;
using testing_cli::ReadFile;

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(testing_cli::NanotuneBinary())) << "nanotune is not built";
    dir_ = fs::temp_directory_path() / ("nanotune_cli_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

TEST_F(CliTest, PredictReproducesTheReferenceOutputsFromPngFrames) {
  fs::create_directories(dir_ / "frames");
  for (int n = 0; n < 4; ++n) {  // the reference inputs of ../shared/models/README.md
    cv::Mat image(96, 160, CV_8UC1);
    for (int r = 0; r < 96; ++r) {
      for (int c = 0; c < 160; ++c) image.at<uint8_t>(r, c) = static_cast<uint8_t>((37 * r + 11 * c + 101 * n) % 256);
    }
    cv::imwrite(P("frames/image" + std::to_string(n) + ".png"), image);
  }
  ASSERT_EQ(RunNanotune("predict --model '" + kSharedModel + "' --images '" + P("frames") + "' --out '" +
                            P("poses.csv") + "'",
                        P("stdout")),
            0);
  std::ifstream csv(P("poses.csv")), reference(std::string(NANOTUNE_SHARED_DIR) + "/models/frontnet160x32_reference.csv");
  std::string header, ref_header;
  std::getline(csv, header);
  std::getline(reference, ref_header);
  EXPECT_EQ(header, "file,x,y,z,phi");
  for (int n = 0; n < 4; ++n) {
    std::string line, ref_line;
    std::getline(csv, line);
    std::getline(reference, ref_line);
    std::replace(line.begin(), line.end(), ',', ' ');
    std::replace(ref_line.begin(), ref_line.end(), ',', ' ');
    std::istringstream ours(line), theirs(ref_line);
    std::string file;
    int index;
    ours >> file;
    theirs >> index;
    EXPECT_EQ(file, "image" + std::to_string(n) + ".png");
    for (int k = 0; k < 4; ++k) {
      double a, b;
      ours >> a;
      theirs >> b;
      EXPECT_NEAR(a, b, 1e-4) << file << " output " << k;
    }
  }
  // The output exists now: a second run refuses to overwrite it.
  EXPECT_NE(RunNanotune("predict --model '" + kSharedModel + "' --images '" + P("frames") + "' --out '" +
                            P("poses.csv") + "'",
                        P("stdout")),
            0);
}

TEST_F(CliTest, PredictRejectsAFrameOfTheWrongSizeByName) {
  fs::create_directories(dir_ / "frames");
  cv::imwrite(P("frames/big.png"), cv::Mat(120, 160, CV_8UC1, cv::Scalar(3)));
  EXPECT_NE(RunNanotune("predict --model '" + kSharedModel + "' --images '" + P("frames") + "' --out '" +
                            P("poses.csv") + "'",
                        P("stdout"), P("stderr")),
            0);
  const std::string err = ReadFile(P("stderr"));
  EXPECT_NE(err.find("big.png"), std::string::npos) << err;
  EXPECT_NE(err.find("160x120"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(P("poses.csv")));
}

TEST_F(CliTest, InfoJsonCountsFrontnet) {
  ASSERT_EQ(RunNanotune("info --model '" + kSharedModel + "' --json", P("info.json")), 0);
  const auto info = nlohmann::json::parse(ReadFile(P("info.json")));
  // DESIGN.md's table: conv 295,712 + BN 960 + FC 7,684.
  EXPECT_EQ(info["parameters"].get<int64_t>(), 295712 + 960 + 7684);
  EXPECT_EQ(info["forward_macs"].get<int64_t>(), 14138880);
}

TEST_F(CliTest, EvaluateAndFinetuneOnASimulatedFlight) {
  sim::FlightSpec spec;
  spec.domain = sim::Domain::kField;
  spec.subject = 2;
  spec.duration_s = 60.0;
  spec.rate_hz = 4.0;
  spec.seed = 3;
  data::WriteFlightLog(sim::SimulateFlight(spec), P("field.lcmlog"));
  ASSERT_EQ(RunNanotune("evaluate --model '" + kSharedModel + "' --flight '" + P("field.lcmlog") + "' --json",
                        P("eval.json")),
            0);
  const auto eval = nlohmann::json::parse(ReadFile(P("eval.json")));
  EXPECT_EQ(eval["frames"].get<int>(), 240);
  EXPECT_GT(eval["mae"].get<double>(), 0.0);
  EXPECT_TRUE(eval.contains("r2"));

  // 512 frames cannot come from a 60 s flight: the error says what is possible, and no
  // model is written.
  const std::string base = "finetune --model '" + kSharedModel + "' --flight '" + P("field.lcmlog") + "' --out '" +
                           P("out.onnx") + "' --method fc --epochs 1";
  EXPECT_NE(RunNanotune(base + " --labels ideal", P("stdout"), P("stderr")), 0);
  EXPECT_NE(ReadFile(P("stderr")).find("duration <="), std::string::npos) << ReadFile(P("stderr"));
  EXPECT_FALSE(fs::exists(P("out.onnx")));
  // A small request trains, but its 10 held-back frames are too little evidence for
  // the check: refused (exit 3), saying what is missing, and nothing is written.
  const std::string small = base + " --labels ideal --size 40 --duration 20 --rate 2 --gap 10";
  EXPECT_EQ(RunNanotune(small, P("stdout"), P("stderr")), 3) << ReadFile(P("stderr"));
  EXPECT_NE(ReadFile(P("stdout")).find("needs 32 labelled frames"), std::string::npos) << ReadFile(P("stdout"));
  EXPECT_NE(ReadFile(P("stdout")).find("has 10 and"), std::string::npos) << ReadFile(P("stdout"));
  EXPECT_FALSE(fs::exists(P("out.onnx")));
  // --no-check trains on all 40 and writes the model.
  ASSERT_EQ(RunNanotune(small + " --no-check", P("stdout"), P("stderr")), 0) << ReadFile(P("stderr"));
  EXPECT_TRUE(fs::exists(P("out.onnx")));
  EXPECT_NE(ReadFile(P("stdout")).find("after fine-tuning"), std::string::npos);
  EXPECT_NE(ReadFile(P("stdout")).find("40 task frames"), std::string::npos) << ReadFile(P("stdout"));
  // Without --method the check chooses among bn, bias_fc and all (refused here, as
  // above); with --no-check there is no check to choose, so the default is all.
  const std::string unnamed = "finetune --model '" + kSharedModel + "' --flight '" + P("field.lcmlog") +
                              "' --out '" + P("auto.onnx") + "' --epochs 1 --labels ideal --size 40 --duration 20 "
                              "--rate 2 --gap 10";
  EXPECT_EQ(RunNanotune(unnamed, P("stdout"), P("stderr")), 3) << ReadFile(P("stderr"));
  for (const char* method : {"bn", "bias_fc", "all"}) {
    EXPECT_NE(ReadFile(P("stdout")).find(std::string("fine-tuned ") + method + " on 30 task frames"), std::string::npos)
        << method << ": " << ReadFile(P("stdout"));
  }
  EXPECT_NE(ReadFile(P("stdout")).find("method auto:"), std::string::npos) << ReadFile(P("stdout"));
  ASSERT_EQ(RunNanotune(unnamed + " --no-check", P("stdout"), P("stderr")), 0) << ReadFile(P("stderr"));
  EXPECT_NE(ReadFile(P("stdout")).find("fine-tuned all on 40 task frames"), std::string::npos) << ReadFile(P("stdout"));
  EXPECT_EQ(ReadFile(P("stdout")).find("method auto"), std::string::npos) << ReadFile(P("stdout"));
  EXPECT_NE(RunNanotune(unnamed + " --no-check --method auto --force", P("stdout"), P("stderr")), 0);
  EXPECT_NE(ReadFile(P("stderr")).find("cannot run with --no-check"), std::string::npos) << ReadFile(P("stderr"));
  // An unknown label setup is named, with the valid ones.
  EXPECT_NE(RunNanotune(base + " --labels sc-magic --force", P("stdout"), P("stderr")), 0);
  EXPECT_NE(ReadFile(P("stderr")).find("sc-magic"), std::string::npos) << ReadFile(P("stderr"));
  EXPECT_NE(ReadFile(P("stderr")).find("t32+sc128"), std::string::npos) << ReadFile(P("stderr"));
}

// The demo as a user first runs it: each fine-tuned row of its table carries the
// check's verdict on the candidate `method auto` chose (every trained model and its
// blend checked), and one named method is that method's trained model, checked alone.
TEST_F(CliTest, DemoPrintsTheChecksVerdictBesideEachModel) {
  // The lines that start with `start` and hold `part`.
  const auto lines_with = [&](const std::string& text, const std::string& start, const std::string& part = "") {
    std::vector<std::string> found;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);) {
      if (line.starts_with(start) && line.find(part) != std::string::npos) found.push_back(line);
    }
    return found;
  };
  ASSERT_EQ(RunNanotune("demo --epochs 1", P("stdout"), P("stderr")), 0) << ReadFile(P("stderr"));
  const std::string out = ReadFile(P("stdout"));
  // Two label setups, three methods, two candidates each.
  EXPECT_EQ(lines_with(out, "   check ").size(), 12u) << out;
  EXPECT_EQ(lines_with(out, "   check ", ", blend 0.5: ").size(), 6u) << out;
  const std::vector<std::string> chosen = lines_with(out, "   method auto: ");
  const std::vector<std::string> rows = lines_with(out, "  fine-tuned, ", "offered");
  ASSERT_EQ(chosen.size(), 2u) << out;
  ASSERT_EQ(rows.size(), 2u) << out;
  for (size_t k = 0; k < rows.size(); ++k) {
    const std::string candidate = chosen[k].substr(chosen[k].find(": ") + 2);
    EXPECT_TRUE(rows[k].ends_with(candidate + ": offered") || rows[k].ends_with(candidate + ": refused, not offered"))
        << rows[k] << " (chosen: " << candidate << ")";
  }
  ASSERT_EQ(RunNanotune("demo --epochs 1 --method all", P("stdout"), P("stderr")), 0) << ReadFile(P("stderr"));
  const std::string named = ReadFile(P("stdout"));
  EXPECT_EQ(named.find("blend"), std::string::npos) << named;
  EXPECT_TRUE(lines_with(named, "   method auto").empty()) << named;
  EXPECT_EQ(lines_with(named, "  fine-tuned, ", "offered").size(), 2u) << named;
  for (const std::string& row : lines_with(named, "  fine-tuned, ", "offered")) {
    EXPECT_TRUE(row.ends_with("all: offered") || row.ends_with("all: refused, not offered")) << row;
  }
}

TEST_F(CliTest, CostTable2JsonHasEveryRow) {
  ASSERT_EQ(RunNanotune("cost --table2 --json", P("t2.json")), 0);
  const auto rows = nlohmann::json::parse(ReadFile(P("t2.json")));
  ASSERT_EQ(rows.size(), 8u);  // 4 methods x sizes 512 and 128
  for (const auto& row : rows) {
    for (const char* key : {"method", "size", "params", "activations_kb", "mmac_per_frame", "gap9_seconds",
                            "gap8_seconds"}) {
      EXPECT_TRUE(row.contains(key)) << key;
    }
  }
}

TEST_F(CliTest, CheckShowsTheVerdictForTwoModelsOnAFlight) {
  sim::FlightSpec spec;
  spec.domain = sim::Domain::kField;
  spec.subject = 3;
  spec.duration_s = 40.0;
  spec.rate_hz = 4.0;
  spec.seed = 4;
  data::WriteFlightLog(sim::SimulateFlight(spec), P("field.lcmlog"));
  // A model against itself: no improvement, so not offered (exit 3), with the evidence.
  const std::string args = "check --current '" + kSharedModel + "' --candidate '" + kSharedModel + "' --flight '" +
                           P("field.lcmlog") + "'";
  EXPECT_EQ(RunNanotune(args + " --json", P("check.json"), P("stderr")), 3) << ReadFile(P("stderr"));
  const auto check = nlohmann::json::parse(ReadFile(P("check.json")));
  EXPECT_FALSE(check["passed"].get<bool>());
  EXPECT_EQ(check["evidence"], "labels");
  EXPECT_EQ(check["labelled_frames"].get<int>(), 160);
  EXPECT_EQ(check["effect"]["mean"]["drop"].get<double>(), 0.0);
  for (const char* output : {"x", "y", "z", "phi"}) EXPECT_TRUE(check["effect"].contains(output)) << output;
  EXPECT_EQ(RunNanotune(args + " --holdback 0.25", P("stdout"), P("stderr")), 3);
  EXPECT_NE(ReadFile(P("stdout")).find("40 labelled held-back frames"), std::string::npos) << ReadFile(P("stdout"));
}

}  // namespace
}  // namespace nanotune
