#pragma once
// Regression metrics of the paper (MAE and R^2 per output x, y, z, phi and their
// means), the fine-tune subject x test subject R^2 matrix, and a guard that flags a
// fine-tuned model whose predictions collapsed towards a constant.
//
// phi is an angle: its errors are wrapped differences, and its "mean" is the circular
// mean atan2(sum sin, sum cos), so SS_tot of phi is the sum of squared wrapped
// deviations from the circular mean, and predicting that mean gives R^2 = 0.

#include <array>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "core/geometry/pose4.h"

namespace nanotune::data {

inline constexpr std::array<const char*, 4> kOutputNames = {"x", "y", "z", "phi"};

struct RegressionMetrics {
  int frames = 0;
  std::array<double, 4> mae{};  // mean |prediction - label| per output (phi wrapped)
  std::array<double, 4> r2{};   // 1 - SS_res / SS_tot per output, as a fraction (not %)
  double mean_mae = 0.0;        // mean over the four outputs
  double mean_r2 = 0.0;
};

// Throws std::invalid_argument when the sizes differ, there are no frames, or an
// output's labels are constant (R^2 undefined).
RegressionMetrics ComputeRegressionMetrics(std::span<const geometry::Pose4d> predictions,
                                           std::span<const geometry::Pose4d> labels);

// The circular mean of angles (radians): atan2(sum sin, sum cos).
double CircularMean(std::span<const double> angles);

// R^2 of every fine-tune subject (rows) on every test subject (columns), averaged
// over the runs (folds) added for each cell.
class SubjectR2Matrix {
 public:
  void Add(const std::string& finetune_subject, const std::string& test_subject, double r2);

  std::vector<std::string> FinetuneSubjects() const;  // sorted
  std::vector<std::string> TestSubjects() const;      // sorted
  // Mean R^2 of a cell; NaN when nothing was added for it.
  double Mean(const std::string& finetune_subject, const std::string& test_subject) const;
  int Runs(const std::string& finetune_subject, const std::string& test_subject) const;
  // A markdown table in percent (the paper's figure), "-" for empty cells.
  std::string ToMarkdown() const;

 private:
  struct Cell {
    double sum = 0.0;
    int runs = 0;
  };
  std::map<std::pair<std::string, std::string>, Cell> cells_;
};

// ---- Degeneration guard ---------------------------------------------------------------

// A model that has degenerated to a (nearly) constant predictor -- the paper's
// sc(a, noisy, unknown) outcome -- has predictions whose spread is a small fraction of
// the labels' spread. Spread = standard deviation (phi: RMS wrapped deviation from the
// circular mean). A healthy model's ratio is near 1 (a perfect one exactly 1); R^2 = 0
// by shrinking towards the mean needs a ratio far above the threshold, so the guard
// does not fire on merely poor models.
struct DegenerationOptions {
  // Degenerate when the mean ratio over outputs is below this.
  double min_mean_spread_ratio = 0.25;
  // An output whose own ratio is below this is reported as collapsed (in `collapsed`
  // and the message) even when the model as a whole is not degenerate.
  double min_output_spread_ratio = 0.25;
};

struct DegenerationVerdict {
  bool degenerate = false;
  std::array<double, 4> spread_ratio{};  // spread(predictions) / spread(labels) per output
  std::array<bool, 4> collapsed{};       // spread_ratio < min_output_spread_ratio
  double mean_spread_ratio = 0.0;
  std::string message;  // human-readable verdict with the ratios
};

// Throws std::invalid_argument when the sizes differ, there are fewer than 2 frames,
// or an output's labels are constant.
DegenerationVerdict CheckDegeneration(std::span<const geometry::Pose4d> predictions,
                                      std::span<const geometry::Pose4d> labels,
                                      const DegenerationOptions& options = {});

}  // namespace nanotune::data
