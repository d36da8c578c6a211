// The project's float forward pass on the real PULP-Frontnet against PyTorch's
// reference outputs, and against OpenCV dnn running the project's own export.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/dnn.hpp>
#include <unistd.h>

#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "test/core_nn/reference_inputs_util.h"

namespace nanotune::nn {
namespace {

TEST(NetworkReferenceTest, PredictMatchesPyTorchReferenceCsv) {
  Network network(ImportOnnx(test_data::SharedModelPath()));
  const auto reference = test_data::ReadReferenceOutputs();
  for (int threads : {1, 2}) {
    network.set_threads(threads);
    const Tensor out = network.Predict(test_data::ReferenceInputs(4));
    for (int n = 0; n < 4; ++n) {
      for (int j = 0; j < 4; ++j) {
        EXPECT_NEAR(out.at(n, j, 0, 0), reference[n][j], 1e-4) << "image " << n << " output " << j;
      }
    }
  }
}

TEST(NetworkReferenceTest, TrainingForwardInEvalSemanticsMatchesPredict) {
  // The training path (unfolded batch norm, running statistics, no dropout) computes
  // the same function as the folded inference path.
  Network network(ImportOnnx(test_data::SharedModelPath()));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kAll,
                             .batch_norm = BatchNormMode::kRunningStatistics,
                             .dropout = false});
  const Tensor images = test_data::ReferenceInputs(4);
  const Tensor trained = network.TrainingForward(images, 0);
  const Tensor predicted = network.Predict(images);
  const auto reference = test_data::ReadReferenceOutputs();
  for (int n = 0; n < 4; ++n) {
    for (int j = 0; j < 4; ++j) {
      EXPECT_NEAR(trained.at(n, j, 0, 0), reference[n][j], 1e-4);
      EXPECT_NEAR(trained.at(n, j, 0, 0), predicted.at(n, j, 0, 0), 1e-5);
    }
  }
}

TEST(NetworkReferenceTest, ANanPixelMakesThatFramesPoseNanAndNoOther) {
  // ONNX (and PyTorch) propagate NaN through Conv, Relu and MaxPool; a fused kernel
  // that clamps with max(x, 0) would hide it and report a finite, wrong pose.
  Network network(ImportOnnx(test_data::SharedModelPath()));
  Tensor images = test_data::ReferenceInputs(2);
  images.at(1, 0, 40, 77) = std::nanf("");
  const auto reference = test_data::ReadReferenceOutputs();
  network.ConfigureTraining({.mode = nn::FineTuneMode::kAll,
                             .batch_norm = BatchNormMode::kRunningStatistics,
                             .dropout = false});
  for (const Tensor& out : {network.Predict(images), network.TrainingForward(images, 0)}) {
    for (int j = 0; j < 4; ++j) {
      EXPECT_NEAR(out.at(0, j, 0, 0), reference[0][j], 1e-4) << "output " << j;
      EXPECT_TRUE(std::isnan(out.at(1, j, 0, 0))) << "output " << j << " is " << out.at(1, j, 0, 0);
    }
  }
}

TEST(NetworkReferenceTest, OpenCvOnOurExportAgreesWithOurForward) {
  // A model that is not the shipped one (initialised, then batch-norm statistics
  // perturbed) so that the agreement is not inherited from the reference file.
  Model model = InitModel(FrontnetSpec(), 7);
  for (auto& layer : model.layers) {
    for (int64_t i = 0; i < layer.running_var.size(); ++i) {
      layer.running_mean[i] = 0.01f * static_cast<float>(i % 7);
      layer.running_var[i] = 1.0f + 0.1f * static_cast<float>(i % 5);
    }
  }
  const std::string path = ::testing::TempDir() + "/nanotune_network_export_" + std::to_string(::getpid()) + ".onnx";
  std::remove(path.c_str());
  ExportOnnx(model, path);
  Network network(model);
  const Tensor images = test_data::ReferenceInputs(3);
  const Tensor ours = network.Predict(images);

  cv::dnn::Net net = cv::dnn::readNetFromONNX(path);
  net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  const int sizes[] = {3, 1, 96, 160};
  cv::Mat blob(4, sizes, CV_32F);
  std::copy(images.data(), images.data() + images.size(), blob.ptr<float>());
  net.setInput(blob, "image");
  const cv::Mat theirs = net.forward().reshape(1, 3);
  for (int n = 0; n < 3; ++n) {
    for (int j = 0; j < 4; ++j) {
      const float expected = theirs.at<float>(n, j);
      EXPECT_NEAR(ours.at(n, j, 0, 0), expected, 1e-4 + 1e-4 * std::abs(expected));
    }
  }
}

}  // namespace
}  // namespace nanotune::nn
