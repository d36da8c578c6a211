#include "apps/nanotune/int8_runs.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <stdexcept>

#include "apps/nanotune/candidate_report.h"
#include "core/geometry/state_consistency.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "quant/int_finetune.h"
#include "quant/int_model_file.h"

namespace nanotune::apps {

using nlohmann::json;

namespace {

class Int8RunModel : public experiments::RunModel {
 public:
  Int8RunModel(const nn::Model& start, const data::Flight& flight, std::span<const int> calibration_frames,
               int threads)
      : float_model_(start), model_(quant::QuantizeOnFlight(start, flight, calibration_frames)), threads_(threads) {}
  void FineTune(const data::Flight& flight, std::span<const int> frames, const train::FineTuneOptions& options) override {
    quant::FineTuneInt(model_, float_model_, flight, frames, options);
  }
  train::Evaluation Evaluate(const data::Flight& flight, std::span<const int> frames) override {
    return quant::EvaluateIntModel(model_, flight, frames, threads_);
  }

 private:
  nn::Model float_model_;  // the description and learning-rate units of FineTuneInt
  quant::IntModel model_;
  int threads_;
};

}  // namespace

experiments::RunPrecision Int8RunPrecision() {
  experiments::RunPrecision precision;
  precision.name = "int8";
  precision.make = [](const nn::Model& start, const data::Flight& flight, std::span<const int> calibration_frames,
                      int threads) -> std::unique_ptr<experiments::RunModel> {
    return std::make_unique<Int8RunModel>(start, flight, calibration_frames, threads);
  };
  return precision;
}

json RegressionJson(const data::RegressionMetrics& m) {
  json outputs = json::object();
  for (int k = 0; k < 4; ++k) outputs[data::kOutputNames[k]] = {{"mae", m.mae[k]}, {"r2", m.r2[k]}};
  return {{"mae", m.mean_mae}, {"r2", m.mean_r2}, {"frames", m.frames}, {"outputs", outputs}};
}

void PrintRegression(const std::string& title, const data::RegressionMetrics& m) {
  std::printf("%-22s MAE %.3f (x %.3f, y %.3f, z %.3f, phi %.3f)  R2 %6.1f%%  [%d frames]\n", title.c_str(),
              m.mean_mae, m.mae[0], m.mae[1], m.mae[2], m.mae[3], 100 * m.mean_r2, m.frames);
}

bool IsInt8Precision(const std::string& precision) {
  if (precision == "int8") return true;
  if (precision == "fp32") return false;
  throw std::invalid_argument("--precision " + precision + " is not one of: fp32 (the float path), int8 (the "
                              "integer GAP8 path)");
}

int FinetuneInt8(const std::string& model_path, const std::string& out, bool force, const data::Flight& flight,
                 const std::string& flight_path, const data::FineTuneSplit& split,
                 const std::vector<int>& train_frames, const std::vector<int>& held_back,
                 const train::CandidateCheckOptions& check_options, const train::FineTuneOptions& options) {
  const nn::Model float_model = nn::ImportOnnx(model_path);
  quant::IntModel model = quant::QuantizeOnFlight(float_model, flight, train_frames);
  std::printf("fine-tune set: %zu frames from [%d, %d) of %s (%zu trained on, %zu held back for the check); "
              "test part: %zu frames (int8 path)\n",
              split.finetune.size(), split.segment_begin, split.segment_end, flight_path.c_str(), train_frames.size(),
              held_back.size(), split.test.size());
  const bool test_labelled = !split.test.empty() && flight.samples[split.test.front()].label.has_value();
  if (test_labelled) {
    PrintRegression("before (int8)", quant::EvaluateIntModel(model, flight, split.test, options.threads).metrics);
  }
  const train::FineTuneReport report = quant::FineTuneInt(model, float_model, flight, train_frames, options);
  for (const std::string& note : report.notes) std::printf("note: %s\n", note.c_str());
  std::printf("fine-tuned %s (int8) on %d task frames + %d pairs in %.1f s (kept %.1f kB per frame for backward)\n",
              std::string(nn::ToString(options.method)).c_str(), report.task_items, report.pairs,
              report.training.seconds, report.training.kept_bytes_per_frame / 1024.0);
  if (test_labelled) {
    const train::Evaluation after = quant::EvaluateIntModel(model, flight, split.test, options.threads);
    PrintRegression("after (int8)", after.metrics);
    if (after.degeneration.degenerate) std::printf("warning: %s\n", after.degeneration.message.c_str());
  }
  const nn::Model dequantized = quant::Dequantize(model, float_model.spec);
  if (!held_back.empty()) {
    // The daemon offers the dequantized weights; the check compares them, as float
    // models, with the model the integer one was quantized from.
    const train::CandidateCheck check = train::CheckCandidate(float_model, dequantized, flight, held_back, check_options);
    PrintCandidateCheck(check);
    if (!check.passed) {
      std::printf("not written: the check refused the candidate (--no-check writes it anyway)\n");
      return kCandidateRefusedExit;
    }
  }
  const bool ntq = out.size() > 4 && out.substr(out.size() - 4) == ".ntq";
  if (ntq) {
    quant::SaveIntModel(model, out, force);
  } else {
    nn::ExportOnnx(dequantized, out, force ? Overwrite::kYes : Overwrite::kNo);
  }
  std::printf("-> %s\n", out.c_str());
  return 0;
}

int EvaluateInt8(const std::string& model_path, const std::string& flight_path, const data::Flight& flight,
                 const std::vector<int>& frames, int threads, bool json_output) {
  nn::Model float_model;
  const quant::IntModel model = quant::LoadOrQuantize(model_path, flight, &float_model);
  const train::Evaluation e = quant::EvaluateIntModel(model, flight, frames, threads);
  // The quantization error itself: integer predictions against the float model's.
  nn::Network network(float_model);
  network.set_threads(threads);
  const std::vector<geometry::Pose4d> float_poses = train::PredictFrames(network, flight, frames);
  const std::vector<geometry::Pose4d> int_poses = quant::PredictFramesInt(model, flight, frames, threads);
  std::array<double, 4> deviation{};
  for (size_t k = 0; k < frames.size(); ++k) {
    const Eigen::Vector4d d = geometry::PoseDifference(int_poses[k], float_poses[k]);
    for (int j = 0; j < 4; ++j) deviation[j] += std::abs(d[j]) / static_cast<double>(frames.size());
  }
  const double mean_deviation = (deviation[0] + deviation[1] + deviation[2] + deviation[3]) / 4;
  if (json_output) {
    json out = RegressionJson(e.metrics);
    out["model"] = model_path;
    out["flight"] = flight_path;
    out["precision"] = "int8";
    out["degenerate"] = e.degeneration.degenerate;
    out["degeneration"] = e.degeneration.message;
    out["vs_float"] = {{"mean_abs", mean_deviation},
                       {"outputs", {{"x", deviation[0]}, {"y", deviation[1]}, {"z", deviation[2]}, {"phi", deviation[3]}}}};
    std::cout << out.dump(2) << std::endl;
  } else {
    PrintRegression(flight_path + " (int8)", e.metrics);
    std::printf("int8 vs fp32 predictions: mean |difference| %.4f (x %.4f, y %.4f, z %.4f, phi %.4f)\n",
                mean_deviation, deviation[0], deviation[1], deviation[2], deviation[3]);
    if (e.degeneration.degenerate) std::printf("warning: %s\n", e.degeneration.message.c_str());
  }
  return 0;
}

}  // namespace nanotune::apps
