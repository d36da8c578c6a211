// The fine-tune worker on its own: the precision argument, progress by epoch, the
// integer (GAP8) path, and a job abandoned mid-way stopping at its epoch's end.
#include "services/finetune_worker.h"

#include <chrono>
#include <cmath>
#include <numeric>
#include <condition_variable>
#include <mutex>
#include <optional>
#include <algorithm>
#include <atomic>
#include <thread>

#include <gtest/gtest.h>

#include "core/data/flight_log.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "quant/int_finetune.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

using namespace services::testing;

TEST(FineTuneRequestTest, PrecisionIsFp32OrInt8AndNothingElse) {
  EXPECT_FALSE(ParseFineTuneRequest(R"({"precision": "fp32"})", "c.lcmlog", 1).int8);
  EXPECT_TRUE(ParseFineTuneRequest(R"({"precision": "int8"})", "c.lcmlog", 1).int8);
  try {
    ParseFineTuneRequest(R"({"precision": "fp16"})", "c.lcmlog", 1);
    FAIL() << "fp16 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("\"fp16\" (valid: fp32, int8)"), std::string::npos) << e.what();
  }
}

// The daemon lets the check choose the method unless the request names one: over 9
// field rooms `auto` kept 45% of the ideal labels' gain where `all` kept 25%, and it was
// never worse (docs/results/self-supervision.md).
TEST(FineTuneRequestTest, TheMethodIsAutoUnlessOneIsNamed) {
  EXPECT_TRUE(ParseFineTuneRequest("{}", "c.lcmlog", 1).auto_method);
  EXPECT_TRUE(ParseFineTuneRequest(R"({"method": "auto"})", "c.lcmlog", 1).auto_method);
  const FineTuneRequest all = ParseFineTuneRequest(R"({"method": "all"})", "c.lcmlog", 1);
  EXPECT_FALSE(all.auto_method);
  EXPECT_EQ(all.options.method, nn::FineTuneMode::kAll);
  const FineTuneRequest bn = ParseFineTuneRequest(R"({"method": "bn"})", "c.lcmlog", 1);
  EXPECT_FALSE(bn.auto_method);
  EXPECT_EQ(bn.options.method, nn::FineTuneMode::kBatchNormOnly);
}

// A user's collection is not the paper's protocol: the t32 task loss takes whole still
// runs (docs/results/self-supervision, "Whole still runs") and the frames 2 s from them
// ("Carried errors"), still counts and dt fit the collection.
TEST(FineTuneRequestTest, TheDefaultsFitAUsersCollection) {
  const FineTuneRequest request = ParseFineTuneRequest("{}", "c.lcmlog", 1);
  EXPECT_EQ(request.options.labels, data::LabelSetup::kT32Sc128);
  EXPECT_TRUE(request.options.task_whole_runs);
  EXPECT_TRUE(request.options.fit_still_counts);
  EXPECT_TRUE(request.options.choose_dt);
  EXPECT_EQ(request.options.carry_error_s, train::kUserCarryError_s);
  EXPECT_FALSE(train::FineTuneOptions{}.task_whole_runs);  // the experiments keep the paper's
  EXPECT_EQ(train::FineTuneOptions{}.carry_error_s, 0.0);
  EXPECT_EQ(ParseFineTuneRequest(R"({"carry_error": 0})", "c.lcmlog", 1).options.carry_error_s, 0.0);
  EXPECT_THROW(ParseFineTuneRequest(R"({"carry_error": -1})", "c.lcmlog", 1), std::invalid_argument);
}

// Where a job's done callback leaves its outcome for the test thread.
struct Job {
  std::mutex mutex;
  std::condition_variable cv;
  std::optional<FineTuneOutcome> outcome;
};

class FineTuneWorkerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string dir = FreshDir("worker");
    collection_ = dir + "/collection.lcmlog";
    data::WriteFlightLog(ShortFlight(sim::Domain::kField, 40, 22, 1'700'000'000'000'000, 3), collection_);
    base_ = std::make_shared<nn::Model>(nn::ImportOnnx(ShippedModel()));
  }
  FineTuneRequest Request(const std::string& args) { return ParseFineTuneRequest(args, collection_, 2); }
  std::string collection_;
  std::shared_ptr<const nn::Model> base_;
};

TEST_F(FineTuneWorkerTest, ProgressRisesByEpochAndTheInt8CandidateIsTheIntegerTrainersModel) {
  for (const char* precision : {"fp32", "int8"}) {
    SCOPED_TRACE(precision);
    FineTuneWorker worker;
    Job job;
    FineTuneRequest request = Request(std::string(R"({"labels": "ideal", "method": "fc", "epochs": 3, "holdback": 0.5, "precision": ")") +
                                      precision + "\"}");
    request.options.progress = false;
    ASSERT_TRUE(worker.Start(request, base_, [&](const FineTuneOutcome& o) {
      std::lock_guard lock(job.mutex);
      job.outcome = o;
      job.cv.notify_all();
    }));
    std::vector<double> seen;
    for (;;) {
      {
        std::unique_lock lock(job.mutex);
        if (job.cv.wait_for(lock, std::chrono::milliseconds(5), [&] { return job.outcome.has_value(); })) break;
      }
      const double p = worker.progress();
      if (seen.empty() || p != seen.back()) seen.push_back(p);
    }
    ASSERT_TRUE(job.outcome->ok) << job.outcome->error;
    EXPECT_EQ(job.outcome->report.training.epochs.size(), 3u);
    // Seen in order and never backwards; the epochs' marks are 0.95 * k / 3.
    for (size_t k = 1; k < seen.size(); ++k) EXPECT_GE(seen[k], seen[k - 1]);
    EXPECT_LE(seen.back(), 1.0);
    while (worker.running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    EXPECT_EQ(worker.progress(), 1.0);
    // The candidate is what the chosen trainer makes of the frames not held back.
    const data::Flight flight = data::ReadFlightLog(collection_).flight;
    const int n = static_cast<int>(flight.samples.size());
    std::vector<int> train_frames(n - static_cast<int>(std::lround(n * request.holdback_fraction)));
    std::iota(train_frames.begin(), train_frames.end(), 0);
    nn::Model expected;
    if (std::string(precision) == "int8") {
      quant::IntModel int_model = quant::QuantizeOnFlight(*base_, flight, train_frames);
      quant::FineTuneInt(int_model, *base_, flight, train_frames, request.options);
      expected = quant::Dequantize(int_model, base_->spec);
    } else {
      nn::Network network(*base_);
      train::FineTune(network, flight, train_frames, request.options);
      expected = network.model();
    }
    const nn::Tensor& fc = job.outcome->model->layers.back().weight;
    const nn::Tensor& want = expected.layers.back().weight;
    ASSERT_EQ(fc.size(), want.size());
    EXPECT_EQ(std::vector<float>(fc.data(), fc.data() + fc.size()), std::vector<float>(want.data(), want.data() + want.size()));
    const nn::Tensor& old = base_->layers.back().weight;
    EXPECT_NE(std::vector<float>(fc.data(), fc.data() + fc.size()), std::vector<float>(old.data(), old.data() + old.size()));
  }
}

// "method": "auto": every method of train::kAutoMethods is trained and checked, the
// progress runs over all their epochs, and the candidate is the best that passed.
TEST_F(FineTuneWorkerTest, MethodAutoTrainsEachMethodAndKeepsTheBestThatPasses) {
  EXPECT_TRUE(Request(R"({"method": "auto"})").auto_method);
  EXPECT_FALSE(Request(R"({"method": "bn"})").auto_method);
  FineTuneWorker worker;
  Job job;
  FineTuneRequest request = Request(R"({"labels": "ideal", "method": "auto", "epochs": 1, "holdback": 0.5})");
  request.options.progress = false;
  ASSERT_TRUE(worker.Start(request, base_, [&](const FineTuneOutcome& o) {
    std::lock_guard lock(job.mutex);
    job.outcome = o;
    job.cv.notify_all();
  }));
  {
    std::unique_lock lock(job.mutex);
    job.cv.wait(lock, [&] { return job.outcome.has_value(); });
  }
  const FineTuneOutcome& outcome = *job.outcome;
  ASSERT_TRUE(outcome.ok) << outcome.error;
  // Each method trained once, then each of its blends checked: method-major order.
  ASSERT_EQ(outcome.trials.size(), train::kAutoMethods.size() * train::kAutoBlends.size());
  for (size_t k = 0; k < outcome.trials.size(); ++k) {
    EXPECT_EQ(outcome.trials[k].method, train::kAutoMethods[k / train::kAutoBlends.size()]);
    EXPECT_EQ(outcome.trials[k].blend, train::kAutoBlends[k % train::kAutoBlends.size()]);
  }
  const auto chosen = std::find_if(outcome.trials.begin(), outcome.trials.end(), [&](const train::MethodTrial& t) {
    return t.method == outcome.method && t.blend == outcome.blend;
  });
  ASSERT_NE(chosen, outcome.trials.end());
  EXPECT_EQ(chosen->check.message, outcome.check.message);
  for (const train::MethodTrial& trial : outcome.trials) {
    if (trial.check.passed) {
      EXPECT_TRUE(outcome.check.passed);
      EXPECT_GE(outcome.check.mean.drop.mean, trial.check.mean.drop.mean);
    }
  }
  while (worker.running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_EQ(worker.progress(), 1.0);
}

TEST_F(FineTuneWorkerTest, AnAbandonedJobStopsAtTheEndOfItsEpoch) {
  FineTuneWorker worker;
  FineTuneRequest request = Request(R"({"labels": "ideal", "epochs": 1000})");
  request.options.progress = false;
  std::atomic<bool> called{false};
  ASSERT_TRUE(worker.Start(request, base_, [&](const FineTuneOutcome&) { called = true; }));
  while (worker.progress() <= 0.0) std::this_thread::sleep_for(std::chrono::milliseconds(2));  // an epoch done
  worker.Abandon();
  // 1000 epochs would take minutes (tens under the sanitizers); the job ends after one.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (worker.running() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_FALSE(worker.running()) << "the abandoned job kept training";
  EXPECT_FALSE(called);
}

}  // namespace
}  // namespace nanotune::services
