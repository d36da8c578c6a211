#pragma once
// The AI-deck bridge: a TCP client of the AI-deck's WiFi image streamer (CPX,
// services/cpx.h) that hands every complete camera image, as a 160x96 Frontnet
// frame, to a callback (`nanotune bridge aideck` publishes them as image_t).

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <string>

#include <opencv2/core.hpp>

#include "services/cpx.h"

namespace nanotune::services {

class AiDeckBridge {
 public:
  using FrameCallback = std::function<void(const cv::Mat& frame)>;
  AiDeckBridge(std::string host, int port, FrameCallback on_frame)
      : host_(std::move(host)), port_(port), on_frame_(std::move(on_frame)) {}

  // Connects, reads until `stop`, the end of the stream or a broken stream, and says
  // which ("stopped", "closed by the streamer", ...). Throws std::runtime_error
  // naming host:port when it cannot connect.
  std::string RunOnce(const std::atomic<bool>& stop);

  int64_t frames() const { return frames_; }
  // Images discarded, by cause (CPX assembly and conversion).
  std::map<std::string, int64_t> discarded() const;

 private:
  std::string host_;
  int port_;
  FrameCallback on_frame_;
  int64_t frames_ = 0;
  std::map<std::string, int64_t> conversion_discards_;
  std::map<std::string, int64_t> assembly_discards_;
};

}  // namespace nanotune::services
