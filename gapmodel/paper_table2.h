#pragma once
// The paper's Table II (fine-tuning methods by workload), as published, and its
// reproduction by the cost model.

#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/nn/model_spec.h"
#include "core/nn/finetune_mode.h"
#include "gapmodel/time_model.h"

namespace nanotune::gapmodel {

inline constexpr int kPaperEpochs = 5;

struct PaperTable2Row {
  nn::FineTuneMode mode;
  int64_t size;           // fine-tuning set, frames
  double params_k;        // trainable parameters, thousands
  double activations_kb;  // stored activations, kB per frame
  double mmac_per_frame;  // training step
  double gap9_seconds;    // 5 epochs at 370 MHz
  double gap8_seconds;    // 5 epochs at 175 MHz, soft-float
};

// The eight rows: all, bn, fc, bias (the paper's "all (b only)") x 512 and 128 frames.
const std::vector<PaperTable2Row>& PaperTable2();

// The 16 Table II times as observations of `spec` on the built-in GAP9 and GAP8.
std::vector<TimingObservation> PaperTimingObservations(const nn::ModelSpec& spec);
// Calibrate(PaperTimingObservations(nn::FrontnetSpec())), computed once.
const Calibration& PaperCalibration();

struct Table2Reproduction {
  PaperTable2Row paper;
  int64_t params = 0;
  double activations_kb = 0;       // (elements x 1 byte + mask bytes) / 1024, as the paper counts
  double mmac_per_frame = 0;       // paper counting
  double mmac_per_frame_tight = 0; // tight counting
  double gap9_seconds = 0;
  double gap8_seconds = 0;
};

std::vector<Table2Reproduction> ReproduceTable2(const nn::ModelSpec& spec, const EfficiencyModel& model);

// Rows as the `nanotune cost --table2 --json` list: ours, the paper's figures, and
// relative differences (ours / paper - 1).
nlohmann::json ToJson(const std::vector<Table2Reproduction>& rows);

}  // namespace nanotune::gapmodel
