#pragma once
// Camera frames (CV_8UC1, 96 x 160) as network input: pixel values 0..255 fed as
// floats, unnormalised, as in the original PULP-Frontnet pipeline.

#include <span>
#include <string>
#include <vector>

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
// An unreadable file (no permission) is reported as unreadable, not as a bad image.
cv::Mat ReadFramePng(const std::string& path);
// The same from the bytes of a PNG file; `what` names it in errors.
cv::Mat DecodeFramePng(std::span<const unsigned char> bytes, const std::string& what);

// The PNG frames of a folder (names ending in .png, any case), sorted by name.
struct FrameFolder {
  std::vector<std::string> paths;  // folder/name, in the order of `frames`
  std::vector<cv::Mat> frames;
};
// Reads and checks every frame before returning, so a bad file fails the whole read
// (naming it) before any work. Throws std::invalid_argument when the folder holds no PNG.
FrameFolder ReadFrameFolder(const std::string& folder);

}  // namespace nanotune::data
