#pragma once
// The `--precision int8` paths of `finetune`, `evaluate` and `experiment`, and what
// `compare` prints: the integer (GAP8) trainer of quant/ run from the command line.

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/data/acquisition.h"
#include "core/data/flight.h"
#include "core/data/metrics.h"
#include "core/experiments/runner.h"
#include "core/train/candidate_check.h"
#include "core/train/finetune.h"

namespace nanotune::apps {

// {"mae", "r2", "frames", "outputs": {"x": {"mae", "r2"}, ...}}
nlohmann::json RegressionJson(const data::RegressionMetrics& m);
void PrintRegression(const std::string& title, const data::RegressionMetrics& m);

// Throws std::invalid_argument naming the value unless it is fp32 or int8.
bool IsInt8Precision(const std::string& precision);

// `finetune --precision int8`: quantizes `model_path` calibrated on the training
// frames, fine-tunes on the integer path on them, checks the dequantized candidate
// against the float model on `held_back` (none: no check) and, unless refused, writes
// `out` (.ntq: the integer model file; otherwise ONNX of the dequantized model).
int FinetuneInt8(const std::string& model_path, const std::string& out, bool force, const data::Flight& flight,
                 const std::string& flight_path, const data::FineTuneSplit& split,
                 const std::vector<int>& train_frames, const std::vector<int>& held_back,
                 const train::CandidateCheckOptions& check_options, const train::FineTuneOptions& options);

// `evaluate --precision int8`: a .ntq file, or an ONNX model quantized on the flight.
int EvaluateInt8(const std::string& model_path, const std::string& flight_path, const data::Flight& flight,
                 const std::vector<int>& frames, int threads, bool json);

// `experiment ... --precision int8`: every run quantizes its start model calibrated on
// the frames the drone has (QuantizeOnFlight on the run's calibration frames), then
// fine-tunes and evaluates it on the integer path.
experiments::RunPrecision Int8RunPrecision();

}  // namespace nanotune::apps
