#include "services/finetune_worker.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <numeric>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/data/flight_log.h"
#include "core/nn/network.h"
#include "quant/int_finetune.h"

namespace nanotune::services {

FineTuneRequest ParseFineTuneRequest(const std::string& args_json, const std::string& default_collection,
                                     int threads) {
  FineTuneRequest request;
  request.collection = default_collection;
  request.auto_method = true;  // the check chooses the method unless "method" names one
  train::FineTuneOptions& o = request.options;
  o.method = nn::FineTuneMode::kAll;
  o.labels = data::LabelSetup::kT32Sc128;
  o.threads = threads;
  o.progress = true;
  o.label = "daemon finetune";
  // A user's collection, not the paper's protocol: fit the setup to what was collected.
  o.fit_still_counts = true;
  o.choose_dt = true;
  o.task_whole_runs = true;
  o.carry_error_s = train::kUserCarryError_s;
  const nlohmann::json args = nlohmann::json::parse(args_json.empty() ? "{}" : args_json);
  if (!args.is_object()) throw std::invalid_argument("finetune: --args must be a JSON object");
  for (const auto& [key, value] : args.items()) {
    if (key == "method") {
      const std::string method = value.get<std::string>();
      request.auto_method = method == "auto";
      if (!request.auto_method) o.method = nn::ParseFineTuneMode(method);
    }
    else if (key == "labels") o.labels = data::ParseLabelSetup(value.get<std::string>());
    else if (key == "epochs") o.epochs = value.get<int>();
    else if (key == "dt") {
      o.dt_s = value.get<double>();
      o.choose_dt = false;  // the user's dt is kept, or refused
    }
    else if (key == "carry_error") o.carry_error_s = value.get<double>();
    else if (key == "seed") o.seed = value.get<uint64_t>();
    else if (key == "lr") o.lr = value.get<double>();
    else if (key == "batch") o.batch_size = value.get<int>();
    else if (key == "collection") request.collection = value.get<std::string>();
    else if (key == "holdback") request.holdback_fraction = value.get<double>();
    else if (key == "swap") request.swap = value.get<bool>();
    else if (key == "precision") {
      const std::string precision = value.get<std::string>();
      if (precision != "fp32" && precision != "float" && precision != "int8") {
        throw std::invalid_argument("finetune: precision \"" + precision + "\" (valid: fp32, int8)");
      }
      request.int8 = precision == "int8";
    } else {
      throw std::invalid_argument("finetune: unknown argument \"" + key +
                                  "\" (valid: method, labels, epochs, dt, carry_error, precision, collection, holdback, "
                                  "seed, lr, batch, swap)");
    }
  }
  if (o.epochs < 1) throw std::invalid_argument("finetune: epochs must be >= 1");
  if (!(o.dt_s > 0)) throw std::invalid_argument("finetune: dt must be > 0");
  if (!(o.carry_error_s >= 0 && std::isfinite(o.carry_error_s))) {
    throw std::invalid_argument("finetune: carry_error must be a finite number of seconds >= 0");
  }
  if (o.batch_size < 1) throw std::invalid_argument("finetune: batch must be >= 1");
  if (!(request.holdback_fraction > 0 && request.holdback_fraction < 1)) {
    throw std::invalid_argument("finetune: holdback must be in (0, 1)");
  }
  if (request.collection.empty()) {
    throw std::invalid_argument("finetune: no collection yet; run `collect` first or pass \"collection\"");
  }
  return request;
}

FineTuneWorker::~FineTuneWorker() { Abandon(); }

void FineTuneWorker::Abandon() {
  {
    std::lock_guard lock(state_->done_mutex);
    state_->abandoned = true;
  }
  if (!thread_.joinable()) return;
  if (state_->running) {
    thread_.detach();
  } else {
    thread_.join();
  }
}

bool FineTuneWorker::Start(FineTuneRequest request, std::shared_ptr<const nn::Model> base, Done done) {
  if (state_->running.exchange(true)) return false;
  if (thread_.joinable()) thread_.join();  // the previous job has finished its work
  {
    std::lock_guard lock(state_->done_mutex);
    if (state_->abandoned) {
      state_->running = false;
      return false;
    }
  }
  std::shared_ptr<State> state = state_;
  state->finished = false;
  {
    std::lock_guard lock(state->mutex);
    state->text = "finetune: reading " + request.collection;
    state->start = std::chrono::steady_clock::now();
  }
  auto say = [state](std::string text) {
    std::lock_guard lock(state->mutex);
    state->text = std::move(text);
  };
  state->epochs_done = 0;
  state->epoch_offset = 0;
  state->epochs_total =
      std::max(1, request.options.epochs) * (request.auto_method ? static_cast<int>(train::kAutoMethods.size()) : 1);
  request.options.on_epoch = [state, say](const train::EpochReport& epoch) {
    state->epochs_done = state->epoch_offset + epoch.epoch;
    say("finetune: epoch " + std::to_string(state->epochs_done.load()) + "/" + std::to_string(state->epochs_total.load()) +
        ", loss " + std::to_string(epoch.loss));
    std::lock_guard lock(state->done_mutex);
    return !state->abandoned;  // an abandoned job stops at the end of its epoch
  };
  thread_ = std::thread([state, say, request = std::move(request), base = std::move(base), done = std::move(done)]() {
    // Lower priority for this thread and the OpenMP threads it creates (Linux
    // priorities are per thread and inherited), so inference wins the cores. (SCHED_IDLE
    // was tried: p99 3.4 ms against 4.1 with two training threads on two cores, but it
    // starves training whenever anything else runs. Leaving inference a core, the
    // daemon's default, is what keeps p99 under 2 ms.)
    setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), 10);
    FineTuneOutcome outcome;
    const auto start = std::chrono::steady_clock::now();
    try {
      const data::Flight flight = data::ReadFlightLog(request.collection).flight;
      std::vector<int> frames(flight.samples.size());
      std::iota(frames.begin(), frames.end(), 0);
      if (frames.size() < 8) {
        throw std::invalid_argument("the collection " + request.collection + " has " +
                                    std::to_string(frames.size()) + " frames: too few to fine-tune and hold some back");
      }
      // Named, not a structured binding: the training lambda below captures them (C++20
      // allows capturing bindings, clang before 16 does not).
      const train::HoldBackSplit split = train::SplitHoldBack(frames, request.holdback_fraction);
      const std::vector<int>& train_frames = split.train;
      const std::vector<int>& held_back = split.held_back;
      const int held = static_cast<int>(held_back.size());
      say("finetune: " + std::to_string(train_frames.size()) + " frames, " + std::to_string(request.options.epochs) +
          " epochs, " + std::to_string(held) + " held back");
      const auto train_with = [&](nn::FineTuneMode method) {
        train::FineTuneOptions options = request.options;
        options.method = method;
        if (request.int8) {
          quant::IntModel int_model = quant::QuantizeOnFlight(*base, flight, train_frames);
          train::FineTuneReport report = quant::FineTuneInt(int_model, *base, flight, train_frames, options);
          state->epoch_offset += options.epochs;
          return std::pair(quant::Dequantize(int_model, base->spec), std::move(report));
        }
        nn::Network network(*base);
        train::FineTuneReport report = train::FineTune(network, flight, train_frames, options);
        state->epoch_offset += options.epochs;
        return std::pair(network.model(), std::move(report));
      };
      const train::CandidateCheckOptions check_options{
          .dt_s = request.options.dt_s, .seed = request.options.seed, .threads = request.options.threads};
      std::shared_ptr<nn::Model> model;
      if (request.auto_method) {
        train::MethodChoice choice =
            train::ChooseMethod(*base, flight, held_back, train::kAutoMethods, train_with, check_options);
        outcome.report = choice.best().report;
        outcome.check = choice.best().check;
        outcome.method = choice.best().method;
        outcome.blend = choice.best().blend;
        outcome.trials = std::move(choice.trials);
        model = std::make_shared<nn::Model>(std::move(choice.model));
      } else {
        outcome.method = request.options.method;
        auto [trained, report] = train_with(request.options.method);
        outcome.report = std::move(report);
        model = std::make_shared<nn::Model>(std::move(trained));
        say("finetune: checking on " + std::to_string(held) + " held-back frames");
        outcome.check = train::CheckCandidate(*base, *model, flight, held_back, check_options);
      }
      outcome.model = std::move(model);
      outcome.ok = true;
    } catch (const std::exception& e) {
      outcome.error = e.what();
    }
    outcome.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    say(outcome.ok ? "finetune: " + outcome.check.message : "finetune failed: " + outcome.error);
    state->finished = true;
    {
      std::lock_guard lock(state->done_mutex);
      if (!state->abandoned) done(outcome);
    }
    state->running = false;
  });
  return true;
}

double FineTuneWorker::progress() const {
  if (state_->finished) return 1.0;
  if (!state_->running) return -1.0;
  // Training is most of a job; the check on the held-back frames is the rest.
  return 0.95 * state_->epochs_done.load() / state_->epochs_total.load();
}

std::string FineTuneWorker::progress_text() const {
  std::lock_guard lock(state_->mutex);
  if (!state_->running) return state_->text;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - state_->start).count();
  std::ostringstream out;
  out << state_->text << " (" << static_cast<int>(elapsed) << " s)";
  return out.str();
}

}  // namespace nanotune::services
