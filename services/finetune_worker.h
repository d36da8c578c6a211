#pragma once
// The fine-tune worker: one background job at a time that fine-tunes a copy of the
// live model on a collected flight (core/train/finetune.h) and checks the result
// on the flight's held-back frames (services/model_check.h). It runs on its own
// thread with its own OpenMP threads at a lower scheduling priority (nice +10), so
// that inference, which has its own thread, is never delayed by it.

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "core/train/finetune.h"
#include "services/model_check.h"
#include "services/model_store.h"

namespace nanotune::services {

struct FineTuneRequest {
  train::FineTuneOptions options;
  std::string collection;          // flight log path
  double holdback_fraction = 0.25; // the flight's last frames, kept for the check
  bool swap = false;               // go live at once when the check passes
};
// Reads {"method", "labels", "epochs", "dt", "precision", "collection", "holdback",
// "seed", "lr", "batch", "swap"}; throws std::invalid_argument naming a bad value.
// `default_collection` is used when "collection" is absent; `threads` for training.
FineTuneRequest ParseFineTuneRequest(const std::string& args_json, const std::string& default_collection,
                                     int threads);

struct FineTuneOutcome {
  bool ok = false;              // trained and checked (check.passed says whether it is better)
  std::string error;            // why not, when !ok
  std::shared_ptr<const nn::Model> model;
  CandidateCheck check;
  train::FineTuneReport report;
  double seconds = 0.0;
};

class FineTuneWorker {
 public:
  using Done = std::function<void(const FineTuneOutcome&)>;
  ~FineTuneWorker();

  // False when a job is running. `done` runs on the worker thread at the end.
  bool Start(FineTuneRequest request, std::shared_ptr<const nn::Model> base, Done done);
  bool running() const { return running_.load(); }
  // 0 at the start, 1 when done (FineTune reports no progress by epoch yet), and
  // a line for status.
  double progress() const;
  std::string progress_text() const;

 private:
  void Join();

  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> finished_{false};
  mutable std::mutex mutex_;
  std::string text_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace nanotune::services
