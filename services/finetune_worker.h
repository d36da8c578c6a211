#pragma once
// The fine-tune worker: one background job at a time that fine-tunes a copy of the
// live model on a collected flight (core/train/finetune.h) and checks the result
// on the flight's held-back frames (core/train/candidate_check.h). It runs on its own
// thread with its own OpenMP threads at a lower scheduling priority (nice +10), so
// that inference, which has its own thread, is not delayed by it.

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/train/finetune.h"
#include "core/train/candidate_check.h"
#include "core/train/method_choice.h"
#include "services/model_store.h"

namespace nanotune::services {

struct FineTuneRequest {
  train::FineTuneOptions options;
  std::string collection;          // flight log path
  double holdback_fraction = 0.25; // the flight's last frames, kept for the check
  bool swap = false;               // go live at once when the check passes
  // The GAP8 integer trainer (quant/): the live model is quantized on the collection,
  // fine-tuned in integers, and its dequantized weights are the candidate.
  bool int8 = false;
  // "method": "auto" (the daemon's default): each of train::kAutoMethods and its blends
  // with the live model (train::kAutoBlends), the check chooses
  // (core/train/method_choice.h).
  bool auto_method = false;
};
// Reads {"method" (a method's name or auto), "labels", "epochs", "dt", "precision" (fp32 or int8), "collection",
// "holdback", "seed", "lr", "batch", "swap"}; throws std::invalid_argument naming a bad value.
// `default_collection` is used when "collection" is absent; `threads` for training.
FineTuneRequest ParseFineTuneRequest(const std::string& args_json, const std::string& default_collection,
                                     int threads);

struct FineTuneOutcome {
  bool ok = false;              // trained and checked (check.passed says whether it is better)
  std::string error;            // why not, when !ok
  std::shared_ptr<const nn::Model> model;
  train::CandidateCheck check;
  train::FineTuneReport report;
  nn::FineTuneMode method = nn::FineTuneMode::kAll;  // the candidate's (method auto: the chosen one)
  double blend = 1.0;  // the share of the trained change kept (train::kAutoBlends)
  std::vector<train::MethodTrial> trials;  // method auto: every method tried, with its check
  double seconds = 0.0;
};

class FineTuneWorker {
 public:
  using Done = std::function<void(const FineTuneOutcome&)>;
  // Abandons a running job (see Abandon()).
  ~FineTuneWorker();

  // False when a job is running. `done` runs on the worker thread at the end.
  bool Start(FineTuneRequest request, std::shared_ptr<const nn::Model> base, Done done);
  bool running() const { return state_->running.load(); }
  // The share done: 0 at the start, 0.95 after the last epoch, 1 when checked (-1
  // when idle); and a line for status (the epoch and its loss while training).
  double progress() const;
  std::string progress_text() const;
  // Lets a running job go: its `done` will not be called (waits for one in progress),
  // training stops at the end of the current epoch, and the thread is detached: a
  // daemon asked to stop must not wait for a fine-tune whose result it would discard
  // anyway (nothing of it is on disk before `done`).
  void Abandon();

 private:
  // Shared with the job's thread, which may outlive the worker after Abandon().
  struct State {
    std::atomic<bool> running{false};
    std::atomic<bool> finished{false};
    std::atomic<int> epochs_done{0}, epochs_total{1};
    std::atomic<int> epoch_offset{0};  // epochs of the methods before this one (method auto)
    std::mutex mutex;
    std::string text;
    std::chrono::steady_clock::time_point start;
    std::mutex done_mutex;
    bool abandoned = false;
  };
  std::shared_ptr<State> state_ = std::make_shared<State>();
  std::thread thread_;
};

}  // namespace nanotune::services
