#include "core/data/frame_tensor.h"

#include <stdexcept>

#include <opencv2/imgcodecs.hpp>

#include "core/data/flight.h"

namespace nanotune::data {

void CheckFrame(const cv::Mat& frame, const std::string& what) {
  if (frame.empty()) throw std::invalid_argument(what + ": empty image");
  if (frame.type() != CV_8UC1) {
    throw std::invalid_argument(what + ": expected an 8-bit gray-scale image, got " +
                                std::to_string(frame.channels()) + " channel(s) of depth " +
                                std::to_string(frame.depth()) + " (OpenCV code)");
  }
  if (frame.cols != kFrameWidth || frame.rows != kFrameHeight) {
    throw std::invalid_argument(what + ": expected " + std::to_string(kFrameWidth) + "x" +
                                std::to_string(kFrameHeight) + " pixels, got " + std::to_string(frame.cols) +
                                "x" + std::to_string(frame.rows) + " (frames are never resized)");
  }
}

void FrameToSample(const cv::Mat& frame, int n, nn::Tensor* images) {
  float* out = images->sample(n);
  for (int r = 0; r < kFrameHeight; ++r) {
    const uint8_t* row = frame.ptr<uint8_t>(r);
    for (int c = 0; c < kFrameWidth; ++c) *out++ = static_cast<float>(row[c]);
  }
}

void FramesToTensor(std::span<const cv::Mat> frames, nn::Tensor* images) {
  images->Resize(nn::Shape{static_cast<int>(frames.size()), 1, kFrameHeight, kFrameWidth});
  for (size_t n = 0; n < frames.size(); ++n) FrameToSample(frames[n], static_cast<int>(n), images);
}

cv::Mat ReadFramePng(const std::string& path) {
  cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) throw std::invalid_argument(path + ": not a readable image");
  CheckFrame(image, path);
  return image;
}

}  // namespace nanotune::data
