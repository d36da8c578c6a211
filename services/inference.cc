#include "services/inference.h"

#include <cmath>

#include "core/data/frame_tensor.h"
#include "core/nn/network.h"

namespace nanotune::services {

InferenceWorker::InferenceWorker(StoredModel model, int threads, size_t queue_capacity, Publish publish,
                                 Reject reject)
    : threads_(threads),
      queue_(queue_capacity),
      publish_(std::move(publish)),
      reject_(std::move(reject)),
      current_(std::move(model)) {
  thread_ = std::thread([this] { Run(); });
}

InferenceWorker::~InferenceWorker() { Stop(); }

void InferenceWorker::Stop() {
  stop_ = true;
  queue_.Close();
  if (thread_.joinable()) thread_.join();
}

void InferenceWorker::SetModel(StoredModel model) {
  std::lock_guard lock(mutex_);
  pending_ = std::move(model);
  has_pending_ = true;
}

StoredModel InferenceWorker::model() const {
  std::lock_guard lock(mutex_);
  return has_pending_ ? pending_ : current_;
}

void InferenceWorker::Run() {
  std::unique_ptr<nn::Network> network;
  std::string id;
  auto install = [&](const StoredModel& stored) {
    network = std::make_unique<nn::Network>(*stored.model);
    network->set_threads(threads_);
    id = stored.id;
  };
  {
    std::lock_guard lock(mutex_);
    install(current_);
  }
  nn::Tensor images(nn::Shape{1, 1, 96, 160});
  while (!stop_) {
    std::optional<FrameJob> job = queue_.Pop(std::chrono::milliseconds(100));
    if (!job) continue;
    {
      std::lock_guard lock(mutex_);
      if (has_pending_) {
        current_ = std::move(pending_);
        has_pending_ = false;
        install(current_);
      }
    }
    data::FrameToSample(job->image, 0, &images);
    const nn::Tensor output = network->Predict(images);
    const float* p = output.sample(0);
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]) || !std::isfinite(p[3])) {
      reject_(*job);
      continue;
    }
    PoseResult result;
    result.utime = job->utime;
    result.seq = job->seq;
    result.pose = {p[0], p[1], p[2], geometry::WrapAngle(static_cast<double>(p[3]))};
    result.model_id = id;
    result.latency_us =
        std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - job->arrival).count();
    publish_(result);
  }
}

}  // namespace nanotune::services
