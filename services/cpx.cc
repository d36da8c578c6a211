#include "services/cpx.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace nanotune::services {
namespace {

constexpr uint8_t kImageMagic = 0xBC;
constexpr size_t kImageHeaderBytes = 11;
// CPX roles and function (cpx.h in Bitcraze's firmware): GAP8 -> host, application.
constexpr uint8_t kTargetHost = 3, kSourceGap8 = 4, kFunctionApp = 5;

uint16_t U16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t U32(const uint8_t* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}

void AppendPacket(std::vector<uint8_t>& out, const uint8_t* payload, size_t size, bool last) {
  const uint16_t length = static_cast<uint16_t>(size + 2);
  out.push_back(length & 255);
  out.push_back(length >> 8);
  out.push_back(static_cast<uint8_t>(kTargetHost | (kSourceGap8 << 3) | (last ? 0x40 : 0)));
  out.push_back(kFunctionApp);
  out.insert(out.end(), payload, payload + size);
}

}  // namespace

void CpxStreamParser::Feed(const uint8_t* data, size_t size) {
  if (pos_ > 0 && pos_ == buffer_.size()) {
    buffer_.clear();
    pos_ = 0;
  }
  buffer_.insert(buffer_.end(), data, data + size);
}

std::optional<CpxPacket> CpxStreamParser::Next() {
  if (broken_ || buffered() < 4) return std::nullopt;
  const uint8_t* p = buffer_.data() + pos_;
  const uint16_t length = U16(p);
  if (length < 2) {
    broken_ = true;
    return std::nullopt;
  }
  if (buffered() < 2u + length) return std::nullopt;
  CpxPacket packet;
  packet.target = p[2] & 0x07;
  packet.source = (p[2] >> 3) & 0x07;
  packet.last = (p[2] & 0x40) != 0;
  packet.function = p[3] & 0x3F;
  packet.version = p[3] >> 6;
  packet.payload.assign(p + 4, p + 2 + length);
  pos_ += 2u + length;
  if (pos_ > (1u << 16) && pos_ * 2 > buffer_.size()) {  // keep the buffer from growing
    buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(pos_));
    pos_ = 0;
  }
  return packet;
}

std::optional<CpxImage> CpxImageAssembler::Feed(const CpxPacket& packet) {
  const std::vector<uint8_t>& d = packet.payload;
  const bool header = d.size() == kImageHeaderBytes && d[0] == kImageMagic;
  if (header) {
    if (current_) Discard("truncated_image");
    CpxImage image;
    image.width = U16(&d[1]);
    image.height = U16(&d[3]);
    image.depth = d[5];
    image.format = d[6];
    expected_ = U32(&d[7]);
    current_.reset();
    if (image.width == 0 || image.height == 0 || image.width > kMaxSide || image.height > kMaxSide ||
        expected_ == 0 || expected_ > kMaxImageBytes || (image.format != 0 && image.format != 1)) {
      Discard("bad_header");
      return std::nullopt;
    }
    image.bytes.reserve(expected_);
    current_ = std::move(image);
    return std::nullopt;
  }
  if (!current_) {
    Discard("data_without_header");
    return std::nullopt;
  }
  if (current_->bytes.size() + d.size() > expected_) {
    Discard("image_overrun");
    current_.reset();
    return std::nullopt;
  }
  current_->bytes.insert(current_->bytes.end(), d.begin(), d.end());
  if (current_->bytes.size() < expected_) return std::nullopt;
  std::optional<CpxImage> done = std::move(current_);
  current_.reset();
  return done;
}

std::optional<cv::Size> JpegFrameSize(const std::vector<uint8_t>& bytes) {
  // ITU T.81, B.1: SOI, then marker segments (0xFF, a code, a big-endian length that
  // counts itself) up to the first scan (SOS); fill bytes 0xFF may precede a code.
  const size_t n = bytes.size();
  if (n < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8) return std::nullopt;
  size_t pos = 2;
  while (pos < n) {
    if (bytes[pos] != 0xFF) return std::nullopt;
    while (pos < n && bytes[pos] == 0xFF) ++pos;
    if (pos >= n) return std::nullopt;
    const uint8_t code = bytes[pos++];
    if (code == 0x01 || (code >= 0xD0 && code <= 0xD8)) continue;  // no length field
    if (code == 0xD9 || code == 0xDA) return std::nullopt;          // end, or a scan before any SOF
    if (pos + 2 > n) return std::nullopt;
    const size_t length = (size_t{bytes[pos]} << 8) | bytes[pos + 1];
    if (length < 2 || pos + length > n) return std::nullopt;
    // SOF0..SOF15 but DHT (C4), JPG (C8) and DAC (CC): precision, height, width.
    if (code >= 0xC0 && code <= 0xCF && code != 0xC4 && code != 0xC8 && code != 0xCC) {
      if (length < 7) return std::nullopt;
      const int height = (bytes[pos + 3] << 8) | bytes[pos + 4];
      const int width = (bytes[pos + 5] << 8) | bytes[pos + 6];
      return cv::Size(width, height);
    }
    pos += length;
  }
  return std::nullopt;
}

std::optional<cv::Mat> FrontnetFrameFromCpx(const CpxImage& image, std::string* why) {
  cv::Mat gray;
  if (image.format == 1) {
    const std::optional<cv::Size> stated = JpegFrameSize(image.bytes);
    if (!stated) {
      *why = "undecodable JPEG";
      return std::nullopt;
    }
    if (stated->width != image.width || stated->height != image.height) {
      *why = "JPEG size differs from its CPX header: " + std::to_string(stated->width) + "x" +
             std::to_string(stated->height) + " in a " + std::to_string(image.width) + "x" +
             std::to_string(image.height) + " header; not decoded";
      return std::nullopt;
    }
    gray = cv::imdecode(image.bytes, cv::IMREAD_GRAYSCALE);
    if (gray.empty()) {
      *why = "undecodable JPEG";
      return std::nullopt;
    }
  } else {
    if (image.depth != 1 ||
        image.bytes.size() != static_cast<size_t>(image.width) * image.height * image.depth) {
      *why = "raw image that is not its header's 8-bit size: " + std::to_string(image.bytes.size()) + " bytes, " +
             std::to_string(image.width) + "x" + std::to_string(image.height) + "x" + std::to_string(image.depth) +
             " in the header";
      return std::nullopt;
    }
    gray = cv::Mat(image.height, image.width, CV_8UC1, const_cast<uint8_t*>(image.bytes.data())).clone();
  }
  if (gray.cols == 160 && gray.rows == 96) return gray;
  // Binning to 162 columns, as the Frontnet app on the AI-deck (162x162 from 324x324).
  const double scale = 162.0 / gray.cols;
  const int rows = static_cast<int>(std::lround(gray.rows * scale));
  if (rows < 96) {
    *why = "image too flat for 160x96: " + std::to_string(gray.cols) + "x" + std::to_string(gray.rows);
    return std::nullopt;
  }
  cv::Mat binned;
  cv::resize(gray, binned, cv::Size(162, rows), 0, 0, cv::INTER_AREA);
  return binned(cv::Rect(1, (rows - 96) / 2, 160, 96)).clone();
}

std::vector<uint8_t> EncodeCpxImage(const CpxImage& image, size_t chunk) {
  std::vector<uint8_t> out;
  uint8_t header[kImageHeaderBytes] = {kImageMagic,
                                       static_cast<uint8_t>(image.width & 255), static_cast<uint8_t>(image.width >> 8),
                                       static_cast<uint8_t>(image.height & 255), static_cast<uint8_t>(image.height >> 8),
                                       static_cast<uint8_t>(image.depth), static_cast<uint8_t>(image.format)};
  const uint32_t size = static_cast<uint32_t>(image.bytes.size());
  for (int k = 0; k < 4; ++k) header[7 + k] = static_cast<uint8_t>(size >> (8 * k));
  AppendPacket(out, header, sizeof header, true);
  for (size_t begin = 0; begin < image.bytes.size(); begin += chunk) {
    const size_t n = std::min(chunk, image.bytes.size() - begin);
    AppendPacket(out, image.bytes.data() + begin, n, begin + n == image.bytes.size());
  }
  return out;
}

}  // namespace nanotune::services
