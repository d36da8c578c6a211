#pragma once
// Inference on its own thread: frames from a bounded queue (a frame that finds it
// full is dropped and counted, never queued without bound), one forward pass each
// (core/nn/network.h, batch 1, the thread count given), a pose for every frame
// handed to `publish` at once. A model swap is atomic between two frames: the next
// frame after SetModel() is the first one the new model sees, and every pose names
// the model that produced it. A non-finite output is never published.

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <opencv2/core.hpp>

#include "core/geometry/pose4.h"
#include "services/bounded_queue.h"
#include "services/model_store.h"

namespace nanotune::services {

struct FrameJob {
  int64_t utime = 0;
  int64_t seq = 0;
  cv::Mat image;  // CV_8UC1 96x160
  std::chrono::steady_clock::time_point arrival;
};

struct PoseResult {
  int64_t utime = 0;
  int64_t seq = 0;
  geometry::Pose4d pose;
  std::string model_id;
  int64_t latency_us = 0;  // arrival to the end of the forward pass
};

class InferenceWorker {
 public:
  using Publish = std::function<void(const PoseResult&)>;
  using Reject = std::function<void(const FrameJob&)>;  // a non-finite output
  InferenceWorker(StoredModel model, int threads, size_t queue_capacity, Publish publish, Reject reject);
  ~InferenceWorker();

  // False when the queue is full (the caller counts the drop).
  bool Submit(FrameJob job) { return queue_.TryPush(std::move(job)); }
  void SetModel(StoredModel model);
  StoredModel model() const;
  void Stop();

 private:
  void Run();

  int threads_;
  BoundedQueue<FrameJob> queue_;
  Publish publish_;
  Reject reject_;
  mutable std::mutex mutex_;
  StoredModel current_, pending_;
  bool has_pending_ = false;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace nanotune::services
