// Fuzzes the PNG frame readers (data::DecodeFramePng and data::ReadFrameFolder, which
// `nanotune predict` uses): any bytes must give a 160x96 gray frame or a
// std::exception naming the file.
#include <cstdint>
#include <exception>
#include <span>

#include "core/data/flight.h"
#include "core/data/frame_tensor.h"
#include "test/fuzz/fuzz_file_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const nanotune::fuzz::ScratchFolder folder;
  try {
    const cv::Mat frame = nanotune::data::DecodeFramePng(std::span<const unsigned char>(data, size), "input");
    if (frame.rows != nanotune::data::kFrameHeight || frame.cols != nanotune::data::kFrameWidth) __builtin_trap();
  } catch (const std::exception&) {
  }
  folder.Write("frame.png", data, size);
  try {
    const nanotune::data::FrameFolder read = nanotune::data::ReadFrameFolder(folder.path().string());
    if (read.frames.size() != 1 || read.paths.size() != 1) __builtin_trap();
  } catch (const std::exception&) {
  }
  return 0;
}
