// `nanotune compare --json`, `evaluate --precision int8` and `finetune --precision
// int8` end to end on a short simulated flight: the JSON members the issue names, an
// integer model file that loads, and user errors that name the flag.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/sim/simulator.h"
#include "quant/int_model_file.h"
#include "test/common/cli_runner.h"

namespace nanotune::quant {
namespace {

using testing_cli::RunNanotune;

class QuantCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // One folder per process: ctest runs each test of this suite in a process of its own,
    // two at a time.
    dir_ = new std::filesystem::path(std::filesystem::path(::testing::TempDir()) /
                                     ("quant_cli_" + std::to_string(getpid())));
    std::filesystem::create_directories(*dir_);
    sim::FlightSpec spec;
    spec.duration_s = 40.0;
    spec.seed = 11;
    data::WriteFlightLog(sim::SimulateFlight(spec), Path("flight.lcmlog"));
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
  }
  static std::string Path(const std::string& name) { return (*dir_ / name).string(); }
  static std::string Model() { return std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx"; }
  static std::string Small() {
    return " --size 16 --duration 8 --gap 4 --folds 1 --epochs 1 --batch 8 --threads 2";
  }
  static std::filesystem::path* dir_;
};
std::filesystem::path* QuantCliTest::dir_ = nullptr;

TEST_F(QuantCliTest, CompareJsonHasFloatInt8AndDroneMembers) {
  ASSERT_EQ(RunNanotune("compare --model " + Model() + " --flight " + Path("flight.lcmlog") +
                            " --method fc --labels ideal --json" + Small(),
                        Path("compare.json"), Path("compare.err")),
            0);
  std::ifstream in(Path("compare.json"));
  const nlohmann::json j = nlohmann::json::parse(in);
  for (const char* path : {"float", "int8"}) {
    for (const char* when : {"before", "after"}) {
      const nlohmann::json& m = j.at(path).at(when);
      EXPECT_TRUE(m.at("mae").is_number());
      EXPECT_TRUE(m.at("r2").is_number());
      for (const char* out : {"x", "y", "z", "phi"}) EXPECT_TRUE(m.at("outputs").at(out).at("mae").is_number());
    }
    EXPECT_GT(j.at(path).at("host_s_per_epoch").get<double>(), 0);
    EXPECT_GT(j.at(path).at("kept_bytes_per_frame").get<double>(), 0);
  }
  // fc keeps only the fc input: 1920 features, 4 B in float and 1 B in int8.
  EXPECT_EQ(j["float"]["kept_bytes_per_frame"].get<double>(), 4 * 1920);
  EXPECT_EQ(j["int8"]["kept_bytes_per_frame"].get<double>(), 1920);
  for (const char* chip : {"gap8_int8", "gap8_soft_float", "gap9_float"}) {
    EXPECT_GT(j.at("drone").at(chip).at("seconds").get<double>(), 0);
  }
  // Soft-float costs more than integer kernels on the same chip.
  EXPECT_GT(j["drone"]["gap8_soft_float"]["seconds"].get<double>(), 10 * j["drone"]["gap8_int8"]["seconds"].get<double>());
  EXPECT_TRUE(j["drone"]["assumptions"].is_string());
  // Before fine-tuning the two paths differ by the quantization error only.
  EXPECT_NEAR(j["int8"]["before"]["mae"].get<double>(), j["float"]["before"]["mae"].get<double>(), 0.02);
}

TEST_F(QuantCliTest, FinetuneWritesAnIntegerModelThatEvaluateReads) {
  ASSERT_EQ(RunNanotune("finetune --precision int8 --model " + Model() + " --flight " + Path("flight.lcmlog") +
                            " --out " + Path("tuned.ntq") + " --method bias --labels ideal" + Small() +
                            " --no-check",  // a 16-frame set holds back too little for the check
                        Path("finetune.out"), Path("finetune.err")),
            0);
  EXPECT_NO_THROW(LoadIntModel(Path("tuned.ntq")));
  ASSERT_EQ(RunNanotune("evaluate --precision int8 --json --model " + Path("tuned.ntq") + " --flight " +
                            Path("flight.lcmlog"),
                        Path("evaluate.json")),
            0);
  std::ifstream in(Path("evaluate.json"));
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j.at("precision"), "int8");
  EXPECT_TRUE(j.at("mae").is_number());
}

TEST_F(QuantCliTest, BadPrecisionAndBatchStatisticsAreUserErrors) {
  EXPECT_NE(RunNanotune("evaluate --precision int4 --model " + Model() + " --flight " + Path("flight.lcmlog"),
                        Path("bad.out"), Path("bad.err")),
            0);
  std::ifstream err(Path("bad.err"));
  const std::string text((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("int4"), std::string::npos) << text;
  EXPECT_NE(RunNanotune("finetune --precision int8 --bn batch --model " + Model() + " --flight " +
                            Path("flight.lcmlog") + " --out " + Path("x.ntq") + " --labels ideal" + Small(),
                        Path("bn.out"), Path("bn.err")),
            0);
  std::ifstream bn(Path("bn.err"));
  const std::string bn_text((std::istreambuf_iterator<char>(bn)), std::istreambuf_iterator<char>());
  EXPECT_NE(bn_text.find("--bn"), std::string::npos) << bn_text;
}

}  // namespace
}  // namespace nanotune::quant
