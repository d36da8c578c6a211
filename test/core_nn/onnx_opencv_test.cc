// OpenCV's dnn module as an independent forward-pass oracle: it reproduces PyTorch's
// reference outputs on the shared file, and gives the same outputs on nanotune's export.
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>
#include <unistd.h>

#include "core/nn/onnx_io.h"
#include "test/core_nn/reference_inputs_util.h"

namespace nanotune::nn {
namespace {

constexpr int kImages = 4;

cv::Mat RunOpenCv(const std::string& path) {
  cv::dnn::Net net = cv::dnn::readNetFromONNX(path);
  net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  const Tensor images = test_data::ReferenceInputs(kImages);
  const int sizes[] = {images.shape().n, images.shape().c, images.shape().h, images.shape().w};
  cv::Mat blob(4, sizes, CV_32F);
  std::copy(images.data(), images.data() + images.size(), blob.ptr<float>());
  net.setInput(blob, "image");
  cv::Mat out = net.forward().clone();
  EXPECT_EQ(out.total(), static_cast<size_t>(kImages * 4));
  return out.reshape(1, kImages);
}

TEST(OnnxOpenCvTest, SharedModelReproducesPyTorchReference) {
  const cv::Mat out = RunOpenCv(test_data::SharedModelPath());
  const auto reference = test_data::ReadReferenceOutputs();
  ASSERT_EQ(reference.size(), static_cast<size_t>(kImages));
  for (int n = 0; n < kImages; ++n) {
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(out.at<float>(n, j), reference[n][j], 1e-4) << "image " << n << " output " << j;
  }
}

TEST(OnnxOpenCvTest, ExportedModelGivesSameOutputsAsSharedModel) {
  const std::string path =
      ::testing::TempDir() + "/nanotune_onnx_opencv_export_" + std::to_string(::getpid()) + ".onnx";
  ExportOnnx(ImportOnnx(test_data::SharedModelPath()), path);
  const cv::Mat shared = RunOpenCv(test_data::SharedModelPath());
  const cv::Mat exported = RunOpenCv(path);
  for (int n = 0; n < kImages; ++n) {
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(exported.at<float>(n, j), shared.at<float>(n, j), 1e-5) << "image " << n << " output " << j;
  }
}

}  // namespace
}  // namespace nanotune::nn
