// The PNG frame reader: a 160x96 gray PNG decodes to its pixels; other formats and
// other sizes are refused by name before OpenCV decodes anything.
#include "core/data/frame_tensor.h"

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/data/flight.h"

namespace nanotune::data {
namespace {

using ::testing::HasSubstr;

std::vector<unsigned char> Encode(const cv::Mat& image, const std::string& extension) {
  std::vector<unsigned char> bytes;
  EXPECT_TRUE(cv::imencode(extension, image, bytes)) << extension;
  return bytes;
}

std::string ErrorOf(const std::vector<unsigned char>& bytes) {
  try {
    DecodeFramePng(bytes, "frame.png");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(DecodeFramePng, AGrayFrameOfTheRightSizeDecodesToItsPixels) {
  cv::Mat frame(kFrameHeight, kFrameWidth, CV_8UC1);
  for (int r = 0; r < frame.rows; ++r) {
    for (int c = 0; c < frame.cols; ++c) frame.at<uint8_t>(r, c) = static_cast<uint8_t>(r * 7 + c);
  }
  const cv::Mat decoded = DecodeFramePng(Encode(frame, ".png"), "frame.png");
  ASSERT_EQ(decoded.type(), CV_8UC1);
  EXPECT_EQ(cv::countNonZero(decoded != frame), 0);
}

TEST(DecodeFramePng, OtherFormatsAreRefusedEvenWhenOpenCvCouldReadThem) {
  const cv::Mat frame(kFrameHeight, kFrameWidth, CV_8UC1, cv::Scalar(90));
  for (const char* extension : {".bmp", ".pgm", ".jpg"}) {
    EXPECT_THAT(ErrorOf(Encode(frame, extension)), HasSubstr("frame.png: not a PNG file")) << extension;
  }
  EXPECT_THAT(ErrorOf({}), HasSubstr("not a PNG file"));
}

TEST(DecodeFramePng, TheSizeInTheHeaderIsCheckedBeforeDecoding) {
  std::vector<unsigned char> bytes = Encode(cv::Mat(kFrameHeight, kFrameWidth, CV_8UC1, cv::Scalar(3)), ".png");
  // IHDR declares 2^31 - 1 x 2^31 - 1 pixels (bytes 16-23, big-endian): decoding would
  // ask for exabytes, the check names the size instead.
  for (int at : {16, 20}) {
    bytes[at] = 0x7f;
    bytes[at + 1] = bytes[at + 2] = bytes[at + 3] = 0xff;
  }
  EXPECT_THAT(ErrorOf(bytes), HasSubstr("expected 160x96 pixels, got 2147483647x2147483647"));
  EXPECT_THAT(ErrorOf(Encode(cv::Mat(120, 160, CV_8UC1, cv::Scalar(3)), ".png")), HasSubstr("got 160x120"));
}

TEST(DecodeFramePng, AColourPngIsRefusedNamingItsChannels) {
  EXPECT_THAT(ErrorOf(Encode(cv::Mat(kFrameHeight, kFrameWidth, CV_8UC3, cv::Scalar(1, 2, 3)), ".png")),
              HasSubstr("expected an 8-bit gray-scale image, got 3 channel(s)"));
}

}  // namespace
}  // namespace nanotune::data
