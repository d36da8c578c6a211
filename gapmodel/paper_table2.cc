#include "gapmodel/paper_table2.h"

#include "gapmodel/chip.h"
#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

using nn::FineTuneMode;

const std::vector<PaperTable2Row>& PaperTable2() {
  // Times as printed (m:ss): all 2:03 / 86:51 and 0:31 / 21:43; bn 1:29 / 62:46 and
  // 0:22 / 15:42; fc 0:32 / 22:40 and 0:08 / 5:40; bias 1:29 / 62:31 and 0:22 / 15:38.
  static const std::vector<PaperTable2Row> rows = {
      {FineTuneMode::kAll, 512, 304.4, 217.5, 53.1, 2 * 60 + 3, 86 * 60 + 51},
      {FineTuneMode::kAll, 128, 304.4, 217.5, 53.1, 31, 21 * 60 + 43},
      {FineTuneMode::kBatchNormOnly, 512, 1.0, 146.2, 38.8, 60 + 29, 62 * 60 + 46},
      {FineTuneMode::kBatchNormOnly, 128, 1.0, 146.2, 38.8, 22, 15 * 60 + 42},
      {FineTuneMode::kLastLayerOnly, 512, 7.7, 1.9, 14.3, 32, 22 * 60 + 40},
      {FineTuneMode::kLastLayerOnly, 128, 7.7, 1.9, 14.3, 8, 5 * 60 + 40},
      {FineTuneMode::kBiasOnly, 512, 0.5, 0.8, 38.7, 60 + 29, 62 * 60 + 31},
      {FineTuneMode::kBiasOnly, 128, 0.5, 0.8, 38.7, 22, 15 * 60 + 38},
  };
  return rows;
}

std::vector<TimingObservation> PaperTimingObservations(const nn::ModelSpec& spec) {
  const Chip gap9 = BuiltinChip("gap9");
  const Chip gap8 = BuiltinChip("gap8");
  std::vector<TimingObservation> observations;
  for (const PaperTable2Row& row : PaperTable2()) {
    const MacCounts macs = ComputeStepCost(spec, row.mode).macs;
    observations.push_back({macs, row.size, kPaperEpochs, gap9, row.gap9_seconds});
    observations.push_back({macs, row.size, kPaperEpochs, gap8, row.gap8_seconds});
  }
  return observations;
}

const Calibration& PaperCalibration() {
  static const Calibration calibration = Calibrate(PaperTimingObservations(nn::FrontnetSpec()));
  return calibration;
}

std::vector<Table2Reproduction> ReproduceTable2(const nn::ModelSpec& spec, const EfficiencyModel& model) {
  const Chip gap9 = BuiltinChip("gap9");
  const Chip gap8 = BuiltinChip("gap8");
  std::vector<Table2Reproduction> out;
  for (const PaperTable2Row& row : PaperTable2()) {
    const StepCost step = ComputeStepCost(spec, row.mode);
    Table2Reproduction r;
    r.paper = row;
    r.params = step.trainable_params;
    r.activations_kb = step.stored.Bytes(Precision::kInt8) / 1024.0;
    r.mmac_per_frame = step.macs.Total(Counting::kPaper) * 1e-6;
    r.mmac_per_frame_tight = step.macs.Total(Counting::kTight) * 1e-6;
    r.gap9_seconds = EstimateRun(step, row.size, kPaperEpochs, 0, gap9, model).seconds;
    r.gap8_seconds = EstimateRun(step, row.size, kPaperEpochs, 0, gap8, model).seconds;
    out.push_back(r);
  }
  return out;
}

nlohmann::json ToJson(const std::vector<Table2Reproduction>& rows) {
  auto relative = [](double ours, double paper) { return ours / paper - 1; };
  nlohmann::json out = nlohmann::json::array();
  for (const auto& r : rows) {
    const PaperTable2Row& p = r.paper;
    out.push_back({{"method", std::string(nn::ToString(p.mode))},
                   {"size", p.size},
                   {"epochs", kPaperEpochs},
                   {"params", r.params},
                   {"activations_kb", r.activations_kb},
                   {"mmac_per_frame", r.mmac_per_frame},
                   {"mmac_per_frame_tight", r.mmac_per_frame_tight},
                   {"gap9_seconds", r.gap9_seconds},
                   {"gap8_seconds", r.gap8_seconds},
                   {"paper",
                    {{"params_k", p.params_k},
                     {"activations_kb", p.activations_kb},
                     {"mmac_per_frame", p.mmac_per_frame},
                     {"gap9_seconds", p.gap9_seconds},
                     {"gap8_seconds", p.gap8_seconds}}},
                   {"relative_difference",
                    {{"params", relative(r.params * 1e-3, p.params_k)},
                     {"activations_kb", relative(r.activations_kb, p.activations_kb)},
                     {"mmac_per_frame", relative(r.mmac_per_frame, p.mmac_per_frame)},
                     {"gap9_seconds", relative(r.gap9_seconds, p.gap9_seconds)},
                     {"gap8_seconds", relative(r.gap8_seconds, p.gap8_seconds)}}}});
  }
  return out;
}

}  // namespace nanotune::gapmodel
