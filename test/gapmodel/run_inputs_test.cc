#include "gapmodel/run_inputs.h"

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "core/nn/finetune_mode.h"
#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {
namespace {

TEST(RunInputsTest, DefaultModelIsFrontnet) {
  EXPECT_EQ(LoadModelSpec("").ForwardMacs(), nn::FrontnetSpec().ForwardMacs());
}

// The pretrained network's ONNX file is a second, independent source of the layer
// shapes: every method must cost the same from it as from nn::FrontnetSpec().
TEST(RunInputsTest, RealOnnxModelCostsTheSameAsTheBuiltInDescription) {
  const std::string path = std::string(NANOTUNE_SHARED_DIR) + "/models/frontnet160x32.onnx";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not present";
  const nn::ModelSpec from_file = LoadModelSpec(path);
  const nn::ModelSpec built_in = nn::FrontnetSpec();
  for (nn::FineTuneMode mode : nn::AllFineTuneModes()) {
    const StepCost a = ComputeStepCost(from_file, mode);
    const StepCost b = ComputeStepCost(built_in, mode);
    EXPECT_EQ(a.trainable_params, b.trainable_params) << nn::ToString(mode);
    EXPECT_EQ(a.macs.Total(Counting::kPaper), b.macs.Total(Counting::kPaper)) << nn::ToString(mode);
    EXPECT_EQ(a.stored.elements, b.stored.elements) << nn::ToString(mode);
    EXPECT_EQ(a.stored.mask_bits, b.stored.mask_bits) << nn::ToString(mode);
  }
}

TEST(RunInputsTest, MissingOnnxFileIsAnError) {
  EXPECT_THROW(LoadModelSpec("/nonexistent/model.onnx"), std::runtime_error);
}

}  // namespace
}  // namespace nanotune::gapmodel
