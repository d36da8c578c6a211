#include "core/data/metrics.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>

namespace nanotune::data {
namespace {

using geometry::Pose4d;
using geometry::WrapAngle;

double Component(const Pose4d& p, int k) {
  switch (k) {
    case 0: return p.x;
    case 1: return p.y;
    case 2: return p.z;
    default: return p.phi;
  }
}

void CheckSizes(std::span<const Pose4d> predictions, std::span<const Pose4d> labels,
                size_t min_frames, const char* what) {
  if (predictions.size() != labels.size()) {
    throw std::invalid_argument(std::string(what) + ": " + std::to_string(predictions.size()) +
                                " predictions but " + std::to_string(labels.size()) + " labels");
  }
  if (labels.size() < min_frames) {
    throw std::invalid_argument(std::string(what) + " needs at least " +
                                std::to_string(min_frames) + " frames, got " +
                                std::to_string(labels.size()));
  }
}

// Deviations of one output from its centre (mean; circular mean for phi, wrapped).
std::vector<double> Deviations(std::span<const Pose4d> poses, int k) {
  std::vector<double> values;
  for (const Pose4d& p : poses) values.push_back(Component(p, k));
  double centre = 0.0;
  if (k == 3) {
    centre = CircularMean(values);
  } else {
    for (double v : values) centre += v;
    centre /= static_cast<double>(values.size());
  }
  for (double& v : values) v = k == 3 ? WrapAngle(v - centre) : v - centre;
  return values;
}

double SumOfSquares(const std::vector<double>& values) {
  double sum = 0.0;
  for (double v : values) sum += v * v;
  return sum;
}

void ThrowConstantLabels(int k, const char* what) {
  throw std::invalid_argument(std::string(what) + ": the labels of output " + kOutputNames[k] +
                              " are constant, so its spread (and R^2) is undefined");
}

std::string Percent(double fraction) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.1f", 100.0 * fraction);
  return buffer;
}

}  // namespace

double CircularMean(std::span<const double> angles) {
  double s = 0.0, c = 0.0;
  for (double a : angles) {
    s += std::sin(a);
    c += std::cos(a);
  }
  return std::atan2(s, c);
}

RegressionMetrics ComputeRegressionMetrics(std::span<const Pose4d> predictions,
                                           std::span<const Pose4d> labels) {
  CheckSizes(predictions, labels, 1, "regression metrics");
  RegressionMetrics m;
  m.frames = static_cast<int>(labels.size());
  const double n = static_cast<double>(labels.size());
  for (int k = 0; k < 4; ++k) {
    double abs_sum = 0.0, ss_res = 0.0;
    for (size_t f = 0; f < labels.size(); ++f) {
      const double diff = Component(predictions[f], k) - Component(labels[f], k);
      const double e = k == 3 ? WrapAngle(diff) : diff;
      abs_sum += std::abs(e);
      ss_res += e * e;
    }
    const double ss_tot = SumOfSquares(Deviations(labels, k));
    if (!(ss_tot > 0.0)) ThrowConstantLabels(k, "R^2");
    m.mae[k] = abs_sum / n;
    m.r2[k] = 1.0 - ss_res / ss_tot;
    m.mean_mae += m.mae[k] / 4.0;
    m.mean_r2 += m.r2[k] / 4.0;
  }
  return m;
}

void SubjectR2Matrix::Add(const std::string& finetune_subject, const std::string& test_subject,
                          double r2) {
  Cell& cell = cells_[{finetune_subject, test_subject}];
  cell.sum += r2;
  ++cell.runs;
}

std::vector<std::string> SubjectR2Matrix::FinetuneSubjects() const {
  std::set<std::string> names;
  for (const auto& [key, cell] : cells_) names.insert(key.first);
  return {names.begin(), names.end()};
}

std::vector<std::string> SubjectR2Matrix::TestSubjects() const {
  std::set<std::string> names;
  for (const auto& [key, cell] : cells_) names.insert(key.second);
  return {names.begin(), names.end()};
}

double SubjectR2Matrix::Mean(const std::string& finetune_subject,
                             const std::string& test_subject) const {
  const auto it = cells_.find({finetune_subject, test_subject});
  if (it == cells_.end()) return std::numeric_limits<double>::quiet_NaN();
  return it->second.sum / it->second.runs;
}

int SubjectR2Matrix::Runs(const std::string& finetune_subject,
                          const std::string& test_subject) const {
  const auto it = cells_.find({finetune_subject, test_subject});
  return it == cells_.end() ? 0 : it->second.runs;
}

std::string SubjectR2Matrix::ToMarkdown() const {
  const std::vector<std::string> rows = FinetuneSubjects(), cols = TestSubjects();
  std::ostringstream out;
  out << "| fine-tune \\ test |";
  for (const std::string& c : cols) out << " " << c << " |";
  out << "\n|---|";
  for (size_t k = 0; k < cols.size(); ++k) out << "---:|";
  out << "\n";
  for (const std::string& r : rows) {
    out << "| " << r << " |";
    for (const std::string& c : cols) {
      const double v = Mean(r, c);
      out << " " << (std::isnan(v) ? std::string("-") : Percent(v)) << " |";
    }
    out << "\n";
  }
  return out.str();
}

DegenerationVerdict CheckDegeneration(std::span<const Pose4d> predictions,
                                      std::span<const Pose4d> labels,
                                      const DegenerationOptions& options) {
  CheckSizes(predictions, labels, 2, "degeneration guard");
  DegenerationVerdict v;
  for (int k = 0; k < 4; ++k) {
    const double label_spread = std::sqrt(SumOfSquares(Deviations(labels, k)));
    if (!(label_spread > 0.0)) ThrowConstantLabels(k, "degeneration guard");
    v.spread_ratio[k] = std::sqrt(SumOfSquares(Deviations(predictions, k))) / label_spread;
    v.mean_spread_ratio += v.spread_ratio[k] / 4.0;
    v.collapsed[k] = v.spread_ratio[k] < options.min_output_spread_ratio;
  }
  v.degenerate = v.mean_spread_ratio < options.min_mean_spread_ratio;
  std::ostringstream message;
  message << (v.degenerate ? "DEGENERATE: predictions collapsed towards a constant"
                           : "ok: predictions spread like the labels")
          << " (spread ratio prediction/label";
  for (int k = 0; k < 4; ++k) message << " " << kOutputNames[k] << "=" << v.spread_ratio[k];
  message << ", mean " << v.mean_spread_ratio << ", threshold "
          << options.min_mean_spread_ratio << ")";
  for (int k = 0; k < 4; ++k) {
    if (v.collapsed[k]) message << "; output " << kOutputNames[k] << " collapsed";
  }
  v.message = message.str();
  return v;
}

}  // namespace nanotune::data
