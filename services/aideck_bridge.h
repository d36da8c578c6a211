#pragma once
// The AI-deck bridge: a TCP client of the AI-deck's WiFi image streamer (CPX,
// services/cpx.h) that hands every complete camera image, as a 160x96 Frontnet
// frame, to a callback (`nanotune bridge aideck` publishes them as image_t).
//
// The streamer is untrusted and may vanish: the connection attempt and every read are
// bounded by `read_timeout` (a peer that goes silent with its socket open ends the
// connection, and the caller reconnects), TCP keepalive notices a peer that is gone
// without a word, and images are converted on a decoder thread behind a queue of at
// most `max_queued_images`, so a flood never queues more work than that.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <string>

#include <opencv2/core.hpp>

#include "services/cpx.h"

namespace nanotune::services {

struct AiDeckBridgeOptions {
  // No byte for this long (or no connection within it) ends RunOnce. The streamer sends
  // about 10 to 50 images a second, so 5 s of silence is a stall, not a slow frame.
  std::chrono::milliseconds read_timeout{5000};
  // Complete images waiting for the decoder; when full the oldest is dropped (counted
  // "decoder_busy"): the newest frame is the one worth publishing.
  int max_queued_images = 4;
};

class AiDeckBridge {
 public:
  using FrameCallback = std::function<void(const cv::Mat& frame)>;
  AiDeckBridge(std::string host, int port, FrameCallback on_frame, AiDeckBridgeOptions options = {})
      : host_(std::move(host)), port_(port), on_frame_(std::move(on_frame)), options_(options) {}

  // Connects, reads until `stop`, the end of the stream, a broken stream or
  // `read_timeout` of silence, and says which ("stopped", "closed by the streamer",
  // "no data for 5 s ...", ...). Every image read is converted (and `on_frame` called,
  // on the decoder thread) before it returns. Throws std::runtime_error naming
  // host:port when it cannot connect.
  std::string RunOnce(const std::atomic<bool>& stop);

  int64_t frames() const { return frames_; }
  // Images discarded, by cause (CPX assembly, the decoder queue and conversion).
  std::map<std::string, int64_t> discarded() const;

 private:
  int Connect(const std::atomic<bool>& stop) const;

  std::string host_;
  int port_;
  FrameCallback on_frame_;
  AiDeckBridgeOptions options_;
  std::atomic<int64_t> frames_{0};
  std::map<std::string, int64_t> conversion_discards_;
  std::map<std::string, int64_t> assembly_discards_;
};

}  // namespace nanotune::services
