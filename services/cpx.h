#pragma once
// Bitcraze's CPX protocol as the AI-deck's WiFi image streamer speaks it over TCP
// (their public wifi-img-streamer example and opencv-viewer.py), and the camera
// frames it carries turned into the 160x96 frames Frontnet takes.
//
// A CPX packet on TCP: a little-endian uint16 length L of what follows, a routing
// byte (target bits 0-2, source bits 3-5, last-packet bit 6), a function byte
// (function bits 0-5, version bits 6-7), then L - 2 payload bytes. An image is one
// header packet -- magic 0xBC, uint16 width, uint16 height, uint8 depth (bytes per
// pixel), uint8 format (0 raw, 1 JPEG), uint32 size, all little-endian -- followed
// by packets whose payloads concatenate to `size` bytes.
//
// Everything read from the socket is untrusted: lengths are checked against limits
// before any allocation, a header arriving before the previous image is complete
// discards that image (counted), and a stream that cannot be in sync any more (a
// length below 2) is an error that makes the bridge reconnect.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace nanotune::services {

struct CpxPacket {
  uint8_t target = 0, source = 0, function = 0, version = 0;
  bool last = false;
  std::vector<uint8_t> payload;
};

// Splits a TCP byte stream into CPX packets.
class CpxStreamParser {
 public:
  void Feed(const uint8_t* data, size_t size);
  // The next complete packet, if any.
  std::optional<CpxPacket> Next();
  // True once the stream is out of sync (a length below 2); Next() returns nothing then.
  bool broken() const { return broken_; }
  size_t buffered() const { return buffer_.size() - pos_; }

 private:
  std::vector<uint8_t> buffer_;
  size_t pos_ = 0;
  bool broken_ = false;
};

struct CpxImage {
  int width = 0, height = 0, depth = 0, format = 0;  // format 0 raw, 1 JPEG
  std::vector<uint8_t> bytes;
};

// Builds images from CPX packets; counts what it had to discard, by cause.
class CpxImageAssembler {
 public:
  static constexpr uint32_t kMaxImageBytes = 4u << 20;
  static constexpr int kMaxSide = 2048;
  // A complete image, when this packet completes one.
  std::optional<CpxImage> Feed(const CpxPacket& packet);
  const std::map<std::string, int64_t>& discarded() const { return discarded_; }

 private:
  void Discard(const std::string& cause) { ++discarded_[cause]; }
  std::optional<CpxImage> current_;
  uint32_t expected_ = 0;
  std::map<std::string, int64_t> discarded_;
};

// The frame size a JPEG's SOF (start of frame) marker states, read from the marker
// segments before the first scan without decoding anything; nullopt when the bytes are
// not a JPEG or end before a SOF. A decoder allocates what the SOF says: a 354-byte
// JPEG claiming 16000x16000 cost about 300 MB and 1 s to decode into garbage.
std::optional<cv::Size> JpegFrameSize(const std::vector<uint8_t>& bytes);

// The 160x96 gray frame of a streamed image: JPEG decoded (OpenCV), raw 8-bit taken
// as is; the HM01B0's 324x244 (or any image at least 2x as large as 160x96 after
// the scale) binned by INTER_AREA to 162 columns, keeping the aspect ratio, then the
// centre 160x96 cut out; a 160x96 image passes unchanged. nullopt (and `why`) for
// a JPEG whose SOF size is not the CPX header's (checked before decoding, so the
// decode is bounded by CpxImageAssembler::kMaxSide), an undecodable JPEG, a raw size
// that is not width*height*depth, depth != 1 raw, or an image too small for 160x96.
// `why` is "cause" or "cause: details"; the cause alone names the kind (a hostile
// stream cannot make a new kind with every size it invents).
std::optional<cv::Mat> FrontnetFrameFromCpx(const CpxImage& image, std::string* why);

// Encodes one image as a CPX stream (header packet then chunks of `chunk` payload
// bytes): for fake streamers and tests.
std::vector<uint8_t> EncodeCpxImage(const CpxImage& image, size_t chunk = 1020);

}  // namespace nanotune::services
