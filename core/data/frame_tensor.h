#pragma once
// Camera frames (CV_8UC1, 96 x 160) as network input: pixel values 0..255 fed as
// floats, unnormalised, as in the original PULP-Frontnet pipeline.

#include <span>
#include <string>

#include <opencv2/core.hpp>

#include "core/nn/tensor.h"

namespace nanotune::data {

// Throws std::invalid_argument naming `what` (e.g. a file name) when the frame is
// not 8-bit single-channel kFrameHeight x kFrameWidth.
void CheckFrame(const cv::Mat& frame, const std::string& what);

// Copies frames into images [N, 1, 96, 160].
void FramesToTensor(std::span<const cv::Mat> frames, nn::Tensor* images);
// Copies one frame into sample n of images (already sized).
void FrameToSample(const cv::Mat& frame, int n, nn::Tensor* images);

// Reads a gray-scale PNG frame; wrong sizes or colour images are errors, never resized.
cv::Mat ReadFramePng(const std::string& path);

}  // namespace nanotune::data
