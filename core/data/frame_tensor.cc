#include "core/data/frame_tensor.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/data/flight.h"

namespace nanotune::data {

namespace {

void CheckFrameSize(uint64_t cols, uint64_t rows, const std::string& what) {
  if (cols != kFrameWidth || rows != kFrameHeight) {
    throw std::invalid_argument(what + ": expected " + std::to_string(kFrameWidth) + "x" +
                                std::to_string(kFrameHeight) + " pixels, got " + std::to_string(cols) + "x" +
                                std::to_string(rows) + " (frames are never resized)");
  }
}

// The PNG signature and the size in its IHDR chunk, checked before OpenCV sees the
// bytes: imdecode picks a decoder by content, not by name, and some allocate whatever
// their header declares (a fuzzed input made one ask for 3.9 GB), so only a PNG of a
// frame's size is decoded.
void CheckPngHeader(std::span<const unsigned char> bytes, const std::string& what) {
  static constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  static constexpr unsigned char kHeaderChunk[4] = {'I', 'H', 'D', 'R'};
  // signature, then the first chunk: length (4 bytes), type (4), width (4), height (4)
  if (bytes.size() < 24 || !std::equal(std::begin(kSignature), std::end(kSignature), bytes.begin()) ||
      !std::equal(std::begin(kHeaderChunk), std::end(kHeaderChunk), bytes.begin() + 12)) {
    throw std::invalid_argument(what + ": not a PNG file (no PNG signature and IHDR chunk at its start)");
  }
  const auto big_endian = [&](size_t at) {
    return uint64_t{bytes[at]} << 24 | uint64_t{bytes[at + 1]} << 16 | uint64_t{bytes[at + 2]} << 8 | bytes[at + 3];
  };
  CheckFrameSize(big_endian(16), big_endian(20), what);
}

}  // namespace

void CheckFrame(const cv::Mat& frame, const std::string& what) {
  if (frame.empty()) throw std::invalid_argument(what + ": empty image");
  if (frame.type() != CV_8UC1) {
    throw std::invalid_argument(what + ": expected an 8-bit gray-scale image, got " +
                                std::to_string(frame.channels()) + " channel(s) of depth " +
                                std::to_string(frame.depth()) + " (OpenCV code)");
  }
  CheckFrameSize(frame.cols, frame.rows, what);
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

cv::Mat DecodeFramePng(std::span<const unsigned char> bytes, const std::string& what) {
  CheckPngHeader(bytes, what);
  const cv::Mat buffer(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<unsigned char*>(bytes.data()));
  cv::Mat image;
  try {
    image = cv::imdecode(buffer, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw std::invalid_argument(what + ": not a readable image (" + e.what() + ")");
  }
  if (image.empty()) throw std::invalid_argument(what + ": not a readable image");
  CheckFrame(image, what);
  return image;
}

cv::Mat ReadFramePng(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot be opened for reading: " + std::strerror(errno));
  const std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw std::invalid_argument(path + ": reading failed: " + std::strerror(errno));
  return DecodeFramePng(bytes, path);
}

FrameFolder ReadFrameFolder(const std::string& folder) {
  namespace fs = std::filesystem;
  std::error_code error;
  if (!fs::is_directory(folder, error)) throw std::invalid_argument(folder + ": not a folder");
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(folder)) {
    std::string ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (ext == ".png" && entry.is_regular_file(error)) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) throw std::invalid_argument("no PNG files in " + folder);
  FrameFolder result;
  for (const fs::path& file : files) {
    result.paths.push_back(file.string());
    result.frames.push_back(ReadFramePng(file.string()));
  }
  return result;
}

}  // namespace nanotune::data
