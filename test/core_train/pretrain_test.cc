// Pretraining as a library: the learning-rate schedule, the output guards and the
// files a complete (and an incomplete) run leaves.
#include "core/train/pretrain.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/nn/model_spec.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "test/common/synthetic_flight_util.h"

namespace nanotune::train {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("nanotune_pretrain_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(PretrainScheduleTest, CosineRunsFromLrToTheFloor) {
  PretrainOptions options;
  options.epochs = 5;
  options.lr = 1e-3;
  options.min_lr_fraction = 0.1;
  // floor 1e-4; epoch e at t = (e - 1) / 4: 1e-4 + 0.5 * 9e-4 * (1 + cos(pi t)).
  EXPECT_NEAR(PretrainLearningRate(options, 1), 1e-3, 1e-15);
  EXPECT_NEAR(PretrainLearningRate(options, 3), 1e-4 + 4.5e-4, 1e-15);  // cos(pi / 2) = 0
  EXPECT_NEAR(PretrainLearningRate(options, 2), 1e-4 + 4.5e-4 * (1 + std::sqrt(0.5)), 1e-12);
  EXPECT_NEAR(PretrainLearningRate(options, 5), 1e-4, 1e-15);
  options.schedule = LrSchedule::kConstant;
  EXPECT_EQ(PretrainLearningRate(options, 4), 1e-3);
}

TEST(PretrainOutputTest, RefusesAnExistingRecordWithoutOverwrite) {
  const fs::path dir = TempDir("exists");
  const std::string out = (dir / "m.onnx").string();
  std::ofstream(out + ".json") << "{}";
  EXPECT_THROW(CheckPretrainOutput({out, false, {}}), std::invalid_argument);
  EXPECT_NO_THROW(CheckPretrainOutput({out, true, {}}));
  fs::remove_all(dir);
}

TEST(PretrainOutputTest, RefusesAMissingFolder) {
  EXPECT_THROW(CheckPretrainOutput({"/nonexistent_nanotune_folder/m.onnx", false, {}}), std::runtime_error);
}

TEST(PretrainOutputTest, NonFiniteWeightsAreNamed) {
  nn::Model model = nn::InitModel(nn::FrontnetSpec(), 1);
  EXPECT_NO_THROW(CheckFiniteModel(model, "init"));
  model.layers.back().weight[3] = std::numeric_limits<float>::quiet_NaN();
  try {
    CheckFiniteModel(model, "--init x.onnx");
    FAIL() << "a NaN weight was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(model.spec.layers.back().name), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("weight[3]"), std::string::npos) << e.what();
  }
}

TEST(PretrainRunTest, ACompleteRunLeavesTheBestModelAndACompleteRecordOnly) {
  const fs::path dir = TempDir("run");
  const std::string out = (dir / "m.onnx").string();
  data::Flight train = SyntheticFlight(48), val = SyntheticFlight(16);
  // The synthetic drone flies level; give z some spread so that R^2 is defined.
  for (data::Flight* f : {&train, &val}) {
    for (size_t k = 0; k < f->samples.size(); ++k) f->samples[k].label->z += 0.05 * static_cast<double>(k % 4);
  }
  const std::vector<int> train_frames = LabelledFrames(train), val_frames = LabelledFrames(val);
  PretrainOptions options;
  options.epochs = 2;
  options.batch_size = 16;
  options.progress = false;
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 3));
  const PretrainResult result = Pretrain(network, train, train_frames, val, val_frames, options, {out, false, {{"note", "t"}}});
  ASSERT_EQ(result.history.size(), 2u);
  ASSERT_TRUE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out + ".partial"));
  EXPECT_FALSE(fs::exists(out + ".partial.json"));
  nlohmann::json record;
  std::ifstream(out + ".json") >> record;
  EXPECT_TRUE(record.at("complete").get<bool>());
  EXPECT_EQ(record.at("note"), "t");
  EXPECT_EQ(record.at("history").size(), 2u);
  const int best = record.at("best_epoch").get<int>();
  ASSERT_TRUE(best == 1 || best == 2);
  EXPECT_DOUBLE_EQ(record.at("best_val_mae").get<double>(), result.history[best - 1].val_mae);
  // The saved model is the best epoch's: its validation MAE is the recorded one.
  nn::Network saved(nn::ImportOnnx(out));
  EXPECT_NEAR(Evaluate(saved, val, val_frames).mean_mae, result.best_val_mae, 1e-6);
  // A second run to the same place is refused before any work.
  EXPECT_THROW(Pretrain(network, train, train_frames, val, val_frames, options, {out, false, {}}),
               std::invalid_argument);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace nanotune::train
