#include "core/experiments/summary.h"


#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <ostream>
#include <set>
#include <stdexcept>

#include "core/data/metrics.h"
#include "core/util/csv.h"
#include "core/report/markdown.h"
#include "core/report/plot.h"
#include "core/util/atomic_file.h"

namespace nanotune::experiments {
namespace {

namespace fs = std::filesystem;
using report::FormatMeanInterval;
using report::FormatNumber;

// Identifies a grid point (every RunSettings field).
std::string SettingsKey(const RunSettings& s) {
  return std::to_string(s.finetune) + "|" + std::to_string(static_cast<int>(s.start)) + "|" +
         std::string(nn::ToString(s.method)) + "|" + data::ToString(s.labels) + "|" + std::to_string(s.size) +
         "|" + FormatValue(s.rate_hz) + "|" + FormatValue(s.dt_s) + "|" + std::to_string(s.set_size) + "|" +
         std::to_string(s.epochs) + "|" + FormatValue(s.lr) + "|" + FormatValue(s.lambda_sc);
}

std::string LabelsDisplay(data::LabelSetup labels) {
  const data::LabelSetupSpec& spec = data::Spec(labels);
  return std::string(spec.name) + "  " + spec.paper_name;
}

const GroupSummary* Find(const std::vector<GroupSummary>& groups, const std::string& evaluated_on,
                         const std::function<bool(const RunSettings&)>& match) {
  for (const GroupSummary& g : groups) {
    if (g.evaluated_on == evaluated_on && match(g.settings)) return &g;
  }
  return nullptr;
}

const GroupSummary* SimBaseline(const std::vector<GroupSummary>& groups) {
  return Find(groups, "subject",
              [](const RunSettings& s) { return !s.finetune && s.start == StartModel::kSimulation; });
}

std::string MaeCell(const GroupSummary* g) {
  if (g == nullptr) return "-";
  if (g->runs == 0) return g->skipped_runs > 0 ? "impossible" : "-";
  std::string cell = FormatMeanInterval(g->mae.mean, g->mae.half_width);
  if (g->degenerate_runs > 0) cell += " (degenerate " + std::to_string(g->degenerate_runs) + "/" + std::to_string(g->runs) + ")";
  return cell;
}

std::string ChangeCell(const GroupSummary* g, const GroupSummary* baseline) {
  if (g == nullptr || baseline == nullptr || g->runs == 0 || baseline->runs == 0 || !g->settings.finetune) return "-";
  const double change = 100.0 * (g->mae.mean / baseline->mae.mean - 1.0);
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%+.1f%%", change);
  return buffer;
}

// ---- summary.csv ----------------------------------------------------------------------

void WriteSummaryCsv(const std::vector<GroupSummary>& groups, const std::string& path) {
  CsvTable table;
  table.header = {"trained_on", "method",  "labels", "set_size", "size",    "rate_hz", "flight_s",
                  "dt_s",       "epochs", "lr", "lambda_sc", "evaluated_on", "runs", "skipped_runs", "degenerate_runs", "mae", "mae_ci95",
                  "mae_x",      "mae_y",   "mae_z",  "mae_phi",  "r2",      "r2_ci95", "r2_x",
                  "r2_y",       "r2_z",    "r2_phi", "mae_change_vs_baseline_pct", "skip_reason"};
  const GroupSummary* baseline = SimBaseline(groups);
  for (const GroupSummary& g : groups) {
    const RunSettings& s = g.settings;
    const bool has = g.runs > 0;
    auto value = [&](double v) { return has ? FormatValue(v) : std::string("nan"); };
    std::string change = "nan";
    if (has && s.finetune && baseline != nullptr && baseline->runs > 0) {
      change = FormatValue(100.0 * (g.mae.mean / baseline->mae.mean - 1.0));
    }
    std::string reasons;
    for (const std::string& r : g.skip_reasons) reasons += (reasons.empty() ? "" : "; ") + r;
    table.rows.push_back({s.start == StartModel::kRealWorld ? "real" : "sim",
                          s.finetune ? std::string(nn::ToString(s.method)) : "none",
                          s.finetune ? data::ToString(s.labels) : "-", std::to_string(s.set_size),
                          std::to_string(s.size), FormatValue(s.rate_hz), FormatValue(s.flight_seconds()),
                          FormatValue(s.dt_s), std::to_string(s.epochs), FormatValue(s.lr),
                          FormatValue(s.lambda_sc), g.evaluated_on, std::to_string(g.runs), std::to_string(g.skipped_runs),
                          std::to_string(g.degenerate_runs), value(g.mae.mean), value(g.mae.half_width),
                          value(g.output_mae[0]), value(g.output_mae[1]), value(g.output_mae[2]),
                          value(g.output_mae[3]), value(g.r2.mean), value(g.r2.half_width), value(g.output_r2[0]),
                          value(g.output_r2[1]), value(g.output_r2[2]), value(g.output_r2[3]), change, reasons});
  }
  std::string text = CsvLine(table.header);
  for (const CsvRow& row : table.rows) text += CsvLine(row);
  WriteFileAtomically(path, text, Overwrite::kYes);
}

// ---- Figures ----------------------------------------------------------------------------

// A series of the groups matching `match`, x from `x_of`, in increasing x.
report::PlotSeries Series(const std::string& name, const std::vector<GroupSummary>& groups,
                          const std::function<bool(const RunSettings&)>& match,
                          const std::function<double(const RunSettings&)>& x_of,
                          const std::function<std::string(const RunSettings&)>& point_label = {}) {
  std::vector<const GroupSummary*> points;
  for (const GroupSummary& g : groups) {
    if (g.evaluated_on == "subject" && g.runs > 0 && match(g.settings)) points.push_back(&g);
  }
  std::sort(points.begin(), points.end(),
            [&](const GroupSummary* a, const GroupSummary* b) { return x_of(a->settings) < x_of(b->settings); });
  report::PlotSeries series;
  series.name = name;
  for (const GroupSummary* g : points) {
    series.x.push_back(x_of(g->settings));
    series.y.push_back(g->mae.mean);
    series.lower.push_back(g->mae.lower());
    series.upper.push_back(g->mae.upper());
    if (point_label) series.point_labels.push_back(point_label(g->settings));
    if (g->degenerate_runs * 2 > g->runs && series.name.find("degenerate") == std::string::npos) {
      series.name += " [degenerate]";
    }
  }
  return series;
}

void DrawLines(const std::vector<report::PlotSeries>& all_series, report::LinePlotOptions options,
               const std::vector<GroupSummary>& groups, const std::string& path, std::ostream& log) {
  std::vector<report::PlotSeries> series;
  for (const report::PlotSeries& s : all_series) {
    if (!s.x.empty()) series.push_back(s);
  }
  if (series.empty()) {
    log << "  (no completed runs for " << path << ")\n";
    return;
  }
  if (const GroupSummary* b = SimBaseline(groups); b != nullptr && b->runs > 0) options.baseline = b->mae.mean;
  int runs = 0;
  for (const GroupSummary& g : groups) runs = std::max(runs, g.runs);
  options.note = "mean, 95% confidence interval (Student's t) over " + std::to_string(runs) +
                 " runs (subjects x folds); gray: no fine-tuning";
  report::WritePng(path, report::DrawLinePlot(series, options));
  log << "  " << path << "\n";
}

// ---- Per-experiment tables and figures ----------------------------------------------

// R^2 colour scales run 0..100 %, extended down in steps of 20 (to -100 at most) to
// tell negative values apart.
double ColourScaleMinimum(const std::vector<std::vector<double>>& values) {
  double lowest = 0.0;
  for (const auto& row : values) {
    for (double v : row) {
      if (std::isfinite(v)) lowest = std::min(lowest, v);
    }
  }
  return std::max(-100.0, 20.0 * std::floor(lowest / 20.0));
}

struct Output {
  std::string markdown;
};

void Table1(const std::vector<GroupSummary>& groups, const std::vector<RunRow>& rows, const std::string& dir,
            Output& out, std::ostream& log) {
  auto baseline_of = [&](StartModel start) {
    return Find(groups, "subject", [&](const RunSettings& s) { return !s.finetune && s.start == start; });
  };
  const GroupSummary* sim = baseline_of(StartModel::kSimulation);
  const GroupSummary* real = baseline_of(StartModel::kRealWorld);
  auto tuned = [&](const std::string& on) { return Find(groups, on, [](const RunSettings& s) { return s.finetune; }); };
  report::MarkdownTable table;
  table.header = {"Train on", "Fine-tune on", "MAE", "R² [%]", "MAE change", "cfr. Fig. r2_matrix"};
  table.align = {report::Align::kLeft, report::Align::kLeft, report::Align::kRight, report::Align::kRight,
                 report::Align::kRight, report::Align::kLeft};
  auto add = [&](const std::string& train_on, const std::string& fine_tune_on, const GroupSummary* g,
                 const std::string& figure) {
    if (g == nullptr) return;
    table.rows.push_back({train_on, fine_tune_on, MaeCell(g),
                          g->runs > 0 ? FormatMeanInterval(100.0 * g->r2.mean, 100.0 * g->r2.half_width, 1) : "-",
                          ChangeCell(g, sim), figure});
  };
  add("real world (shared PULP-Frontnet), tested on the simulated field flights", "nothing", real, "(A)");
  add("sim.", "nothing", sim, "(B)");
  add("sim.", "environment (other subjects)", tuned("environment"), "(C)");
  add("sim.", "subject", tuned("subject"), "(D)");
  out.markdown += "## Table I (simulated benchmark)\n\n" + table.ToString() +
                  "\nFine-tuning: all (w+b), ideal labels t(a), 512 frames @ 4 Hz over 128 s. \"subject\": tested on "
                  "the fine-tune subject's test frames; \"environment\": on the other subjects' test frames of the "
                  "same fold. MAE and R² are means over the four outputs, ± the 95% interval over runs.\n\n";

  // R^2 per fine-tune subject x test subject (fine-tuned runs), and per model x output.
  data::SubjectR2Matrix matrix;
  std::map<std::string, std::array<std::vector<double>, 5>> by_output;  // row label -> x, y, z, phi, mean
  std::set<int> test_subjects;
  for (const RunRow& row : rows) {
    if (!row.ok()) continue;
    test_subjects.insert(row.test_subject);
    const RunSettings& s = row.settings;
    std::string group;
    if (!s.finetune) {
      if (row.test_subject != row.context.subject) continue;
      group = s.start == StartModel::kRealWorld ? "A: real, no fine-tuning" : "B: sim, no fine-tuning";
    } else {
      matrix.Add("subject" + std::to_string(row.context.subject), "subject" + std::to_string(row.test_subject),
                 row.mean_r2);
      group = row.test_subject == row.context.subject ? "D: fine-tuned, same subject" : "C: fine-tuned, other subject";
    }
    for (int k = 0; k < 4; ++k) by_output[group][k].push_back(100.0 * row.r2[k]);
    by_output[group][4].push_back(100.0 * row.mean_r2);
  }
  if (matrix.FinetuneSubjects().empty()) return;
  out.markdown += "## R² [%] per fine-tune subject (rows) x test subject (columns)\n\n" + matrix.ToMarkdown() + "\n";

  std::vector<std::string> row_labels, column_labels;
  std::vector<std::vector<double>> values;
  auto add_row = [&](const std::string& label, const std::function<double(const std::string&)>& value) {
    row_labels.push_back(label);
    values.emplace_back();
    for (const std::string& column : column_labels) values.back().push_back(value(column));
  };
  for (int t : test_subjects) column_labels.push_back("subject" + std::to_string(t));
  auto baseline_cell = [&](StartModel start, const std::string& test) {
    std::vector<double> v;
    for (const RunRow& row : rows) {
      if (row.ok() && !row.settings.finetune && row.settings.start == start &&
          "subject" + std::to_string(row.test_subject) == test && row.test_subject == row.context.subject) {
        v.push_back(100.0 * row.mean_r2);
      }
    }
    return v.empty() ? std::nan("") : report::MeanConfidenceInterval(v).mean;
  };
  if (real != nullptr) add_row("real, none", [&](const std::string& t) { return baseline_cell(StartModel::kRealWorld, t); });
  add_row("sim, none", [&](const std::string& t) { return baseline_cell(StartModel::kSimulation, t); });
  for (const std::string& f : matrix.FinetuneSubjects()) {
    add_row("FT " + f, [&](const std::string& t) { return 100.0 * matrix.Mean(f, t); });
  }
  report::HeatmapOptions heat;
  heat.title = "R2 [%] by fine-tune subject and test subject";
  heat.row_title = "model (FT = fine-tuned on)";
  heat.column_title = "test subject";
  heat.unit = "R2 %";
  heat.value_min = ColourScaleMinimum(values);
  heat.value_max = 100.0;
  const std::string matrix_path = (fs::path(dir) / "r2_matrix.png").string();
  report::WritePng(matrix_path, report::DrawHeatmap(row_labels, column_labels, values, heat));
  log << "  " << matrix_path << "\n";

  std::vector<std::string> groups_order, outputs = {"x", "y", "z", "phi", "mean"};
  std::vector<std::vector<double>> output_values;
  report::MarkdownTable per_output;
  per_output.header = {"model", "x", "y", "z", "phi", "mean"};
  for (auto& [label, columns] : by_output) {
    groups_order.push_back(label);
    output_values.emplace_back();
    per_output.rows.push_back({label});
    for (const auto& v : columns) {
      const double mean = report::MeanConfidenceInterval(v).mean;
      output_values.back().push_back(mean);
      per_output.rows.back().push_back(FormatNumber(mean, 1));
    }
  }
  out.markdown += "## R² [%] per output (the paper's Fig. r2_matrix A-D)\n\n" + per_output.ToString() + "\n";
  heat.title = "R2 [%] per output: A real / B sim without fine-tuning, C/D fine-tuned";
  heat.value_min = ColourScaleMinimum(output_values);
  heat.row_title = "";
  heat.column_title = "output";
  heat.cell_width = 110;
  const std::string outputs_path = (fs::path(dir) / "r2_outputs.png").string();
  report::WritePng(outputs_path, report::DrawHeatmap(groups_order, outputs, output_values, heat));
  log << "  " << outputs_path << "\n";
}

// A pivot of MAE cells: rows x columns by label, in first-seen order.
void Pivot(const std::vector<GroupSummary>& groups, const std::string& corner,
           const std::function<std::optional<std::string>(const RunSettings&)>& row_of,
           const std::function<std::string(const RunSettings&)>& column_of, Output& out) {
  std::vector<std::string> rows, columns;
  std::map<std::pair<std::string, std::string>, const GroupSummary*> cells;
  for (const GroupSummary& g : groups) {
    if (g.evaluated_on != "subject") continue;
    const std::optional<std::string> row = row_of(g.settings);
    if (!row) continue;
    const std::string column = column_of(g.settings);
    if (std::find(rows.begin(), rows.end(), *row) == rows.end()) rows.push_back(*row);
    if (std::find(columns.begin(), columns.end(), column) == columns.end()) columns.push_back(column);
    cells[{*row, column}] = &g;
  }
  report::MarkdownTable table;
  table.header = {corner};
  table.header.insert(table.header.end(), columns.begin(), columns.end());
  table.align.assign(table.header.size(), report::Align::kRight);
  table.align[0] = report::Align::kLeft;
  for (const std::string& row : rows) {
    table.rows.push_back({row});
    for (const std::string& column : columns) {
      const auto it = cells.find({row, column});
      table.rows.back().push_back(it == cells.end() ? "-" : MaeCell(it->second));
    }
  }
  out.markdown += table.ToString() + "\n";
}

void SetSize(const std::vector<GroupSummary>& groups, const std::string& dir, Output& out, std::ostream& log) {
  out.markdown += "## MAE by acquisition rate (rows) and fine-tune set size (columns)\n\n";
  Pivot(
      groups, "rate \\ size",
      [](const RunSettings& s) -> std::optional<std::string> {
        if (!s.finetune) return std::nullopt;
        return report::FormatShort(s.rate_hz) + " Hz";
      },
      [](const RunSettings& s) { return std::to_string(s.set_size); }, out);
  std::set<double> rates;
  for (const GroupSummary& g : groups) {
    if (g.settings.finetune) rates.insert(g.settings.rate_hz);
  }
  std::vector<report::PlotSeries> series;
  for (auto it = rates.rbegin(); it != rates.rend(); ++it) {
    const double rate = *it;
    series.push_back(Series(
        report::FormatShort(rate) + " Hz", groups, [&](const RunSettings& s) { return s.finetune && s.rate_hz == rate; },
        [](const RunSettings& s) { return double(s.set_size); },
        [](const RunSettings& s) { return report::FormatShort(s.flight_seconds()) + " s"; }));
  }
  report::LinePlotOptions options;
  options.title = "Fine-tuning set acquisition (all (w+b), ideal labels)";
  options.x_label = "fine-tune set size [frames] (labels: flight time)";
  options.y_label = "MAE";
  options.log2_x = true;
  DrawLines(series, options, groups, (fs::path(dir) / "set_size.png").string(), log);
}

void Methods(const std::vector<GroupSummary>& groups, const std::string& dir, Output& out, std::ostream& log) {
  out.markdown += "## MAE by method (rows) and fine-tune set size (columns), each set over the whole segment\n\n";
  Pivot(
      groups, "method \\ size",
      [](const RunSettings& s) -> std::optional<std::string> {
        if (!s.finetune) return std::nullopt;
        return PaperMethodName(s.method);
      },
      [](const RunSettings& s) { return std::to_string(s.set_size); }, out);
  std::vector<report::PlotSeries> series;
  for (nn::FineTuneMode method : nn::AllFineTuneModes()) {
    series.push_back(Series(
        PaperMethodName(method), groups, [&](const RunSettings& s) { return s.finetune && s.method == method; },
        [](const RunSettings& s) { return double(s.set_size); }));
  }
  report::LinePlotOptions options;
  options.title = "Fine-tuning methods (ideal labels)";
  options.x_label = "fine-tune set size [frames], sampled over the 128 s segment";
  options.y_label = "MAE";
  options.log2_x = true;
  options.interval = report::IntervalStyle::kErrorBars;  // five overlapping bands would hide each other
  options.dodge_px = 7.0;
  DrawLines(series, options, groups, (fs::path(dir) / "methods.png").string(), log);
}

void Losses(const std::vector<GroupSummary>& groups, const std::string& dir, Output& out, std::ostream& log) {
  out.markdown += "## MAE by label setup (rows) and state-consistency dt (columns)\n\n";
  Pivot(
      groups, "labels \\ dt",
      [](const RunSettings& s) -> std::optional<std::string> {
        if (!s.finetune) return std::nullopt;
        return LabelsDisplay(s.labels);
      },
      [](const RunSettings& s) {
        return data::Spec(s.labels).state_consistency ? report::FormatShort(s.dt_s) + " s" : std::string("(no dt)");
      },
      out);
  out.markdown += "\"degenerate k/n\": in k of n runs the fine-tuned model's predictions collapsed towards a constant "
                  "(core/data/metrics.h CheckDegeneration).\n\n";
  std::set<double> dts;
  for (const GroupSummary& g : groups) {
    if (g.settings.finetune && data::Spec(g.settings.labels).state_consistency) dts.insert(g.settings.dt_s);
  }
  std::vector<report::PlotSeries> series;
  for (const data::LabelSetupSpec& spec : data::AllLabelSetups()) {
    auto match = [&](const RunSettings& s) { return s.finetune && s.labels == spec.setup; };
    if (spec.state_consistency) {
      series.push_back(Series(LabelsDisplay(spec.setup), groups, match, [](const RunSettings& s) { return s.dt_s; }));
      continue;
    }
    // dt-free setups (ideal): one value, drawn dashed across the dt axis.
    const GroupSummary* g = Find(groups, "subject", match);
    report::PlotSeries flat;
    flat.name = LabelsDisplay(spec.setup);
    flat.dashed = true;
    flat.markers = false;
    if (g != nullptr && g->runs > 0 && !dts.empty()) {
      for (double dt : {*dts.begin(), *dts.rbegin()}) {
        flat.x.push_back(dt);
        flat.y.push_back(g->mae.mean);
        flat.lower.push_back(g->mae.lower());
        flat.upper.push_back(g->mae.upper());
      }
    }
    series.push_back(flat);
  }
  report::LinePlotOptions options;
  options.title = "Self-supervised losses (all (w+b), 512 frames @ 4 Hz)";
  options.x_label = "state-consistency time delta dt [s]";
  options.y_label = "MAE";
  options.log2_x = true;
  options.interval = report::IntervalStyle::kErrorBars;
  options.dodge_px = 6.0;
  options.legend_outside = true;
  options.width = 1280;
  options.height = 680;
  DrawLines(series, options, groups, (fs::path(dir) / "losses.png").string(), log);
}

// The sweep's points, numbered in grid order, and their MAE over the point number.
void Sweep(const std::vector<GroupSummary>& groups, const std::string& dir, Output& out, std::ostream& log) {
  out.markdown += "## Sweep points (sweep.png's x)\n\n";
  report::MarkdownTable table;
  table.header = {"#", "setting", "MAE", "MAE change"};
  table.align = {report::Align::kRight, report::Align::kLeft, report::Align::kRight, report::Align::kRight};
  const GroupSummary* baseline = SimBaseline(groups);
  std::map<std::string, double> number;
  for (const GroupSummary& g : groups) {
    if (!g.settings.finetune || g.evaluated_on != "subject") continue;
    const double k = static_cast<double>(number.size() + 1);
    number.emplace(SettingsKey(g.settings), k);
    table.rows.push_back({report::FormatShort(k), g.settings.Describe(), MaeCell(&g), ChangeCell(&g, baseline)});
  }
  out.markdown += table.ToString() + "\n";
  const std::vector<report::PlotSeries> series = {Series(
      "fine-tuned", groups, [&](const RunSettings& s) { return number.count(SettingsKey(s)) > 0; },
      [&](const RunSettings& s) { return number.at(SettingsKey(s)); })};
  report::LinePlotOptions options;
  options.title = "Sweep: MAE per setting";
  options.x_label = "setting (numbered as in summary.md)";
  options.y_label = "MAE";
  options.interval = report::IntervalStyle::kErrorBars;
  DrawLines(series, options, groups, (fs::path(dir) / "sweep.png").string(), log);
}

void Table2(const std::vector<GroupSummary>& groups, const std::string& dir, Output& out, std::ostream& log) {
  out.markdown += "## Table II: MAE with ideal and self-supervised (SSL) labels\n\n";
  report::MarkdownTable table;
  table.header = {"Method", "Fine-tune set size", "Ideal", "SSL"};
  table.align = {report::Align::kLeft, report::Align::kRight, report::Align::kRight, report::Align::kRight};
  const GroupSummary* baseline = SimBaseline(groups);
  table.rows.push_back({"No fine-tuning", "-", MaeCell(baseline), MaeCell(baseline)});
  std::vector<nn::FineTuneMode> methods;
  for (const GroupSummary& g : groups) {
    if (g.settings.finetune && std::find(methods.begin(), methods.end(), g.settings.method) == methods.end()) {
      methods.push_back(g.settings.method);
    }
  }
  std::vector<report::PlotSeries> series;
  for (nn::FineTuneMode method : methods) {
    for (int size : {512, 128}) {
      auto cell = [&](bool ssl) {
        return Find(groups, "subject", [&](const RunSettings& s) {
          return s.finetune && s.method == method && s.set_size == size &&
                 (s.labels == data::LabelSetup::kIdeal) != ssl;
        });
      };
      table.rows.push_back({PaperMethodName(method), std::to_string(size), MaeCell(cell(false)), MaeCell(cell(true))});
    }
    for (bool ssl : {false, true}) {
      report::PlotSeries s = Series(
          PaperMethodName(method) + (ssl ? ", SSL" : ", ideal"), groups,
          [&](const RunSettings& r) { return r.finetune && r.method == method && (r.labels == data::LabelSetup::kIdeal) != ssl; },
          [](const RunSettings& r) { return double(r.set_size); });
      s.dashed = ssl;
      s.color_index = static_cast<int>(std::find(methods.begin(), methods.end(), method) - methods.begin());
      series.push_back(s);
    }
  }
  out.markdown += table.ToString() +
                  "\nIdeal: t(a) on 512 frames @ 4 Hz or 128 frames @ 1 Hz over the 128 s segment. SSL (dt 2 s): "
                  "t32+sc on the 512 frames; for 128, t32+sc128 (state consistency on 128 subject-still frames of "
                  "the 512).\n\n";
  report::LinePlotOptions options;
  options.title = "Table II: methods with ideal (solid) and self-supervised (dashed) labels";
  options.x_label = "fine-tune set size [frames]";
  options.y_label = "MAE";
  options.log2_x = true;
  options.interval = report::IntervalStyle::kErrorBars;
  options.dodge_px = 6.0;
  DrawLines(series, options, groups, (fs::path(dir) / "table2.png").string(), log);
}

void AllSettingsTable(const std::vector<GroupSummary>& groups, Output& out) {
  const GroupSummary* baseline = SimBaseline(groups);
  report::MarkdownTable table;
  table.header = {"setting", "evaluated on", "runs", "MAE", "R² [%]", "MAE change", "MAE x / y / z / phi"};
  table.align = {report::Align::kLeft, report::Align::kLeft, report::Align::kRight, report::Align::kRight,
                 report::Align::kRight, report::Align::kRight, report::Align::kRight};
  for (const GroupSummary& g : groups) {
    std::string runs = std::to_string(g.runs);
    if (g.skipped_runs > 0) runs += " (+" + std::to_string(g.skipped_runs) + " impossible)";
    std::string outputs = "-";
    if (g.runs > 0) {
      outputs = FormatNumber(g.output_mae[0]) + " / " + FormatNumber(g.output_mae[1]) + " / " +
                FormatNumber(g.output_mae[2]) + " / " + FormatNumber(g.output_mae[3]);
    }
    table.rows.push_back({g.settings.Describe(), g.evaluated_on, runs, MaeCell(&g),
                          g.runs > 0 ? FormatMeanInterval(100.0 * g.r2.mean, 100.0 * g.r2.half_width, 1) : "-",
                          ChangeCell(&g, baseline), outputs});
  }
  out.markdown += "## All settings\n\n" + table.ToString() + "\n";
  for (const GroupSummary& g : groups) {
    for (const std::string& reason : g.skip_reasons) {
      out.markdown += "- impossible: " + g.settings.Describe() + ": " + report::MarkdownCell(reason) + "\n";
    }
  }
}

}  // namespace

std::string PaperMethodName(nn::FineTuneMode method) {
  switch (method) {
    case nn::FineTuneMode::kAll: return "all (w+b)";
    case nn::FineTuneMode::kBatchNormOnly: return "bn (w+b)";
    case nn::FineTuneMode::kLastLayerOnly: return "fc (w+b)";
    case nn::FineTuneMode::kBiasOnly: return "all (b)";
    case nn::FineTuneMode::kBiasAndLastLayer: return "all (b) + fc (w+b)";
  }
  return "?";
}

std::vector<GroupSummary> Summarize(const Experiment& experiment, const std::vector<RunRow>& rows) {
  // The last row of each (run, test subject).
  std::map<std::pair<std::string, int>, const RunRow*> latest;
  for (const RunRow& row : rows) latest[{RunKey(row.settings, row.context), row.test_subject}] = &row;

  struct Accumulator {
    RunSettings settings;
    std::string evaluated_on;
    std::map<std::string, std::vector<const RunRow*>> runs;  // run key -> its rows in the group
  };
  std::map<std::pair<std::string, std::string>, Accumulator> groups;
  for (const auto& [id, row] : latest) {
    const std::string evaluated_on = row->test_subject == row->context.subject ? "subject" : "environment";
    if (evaluated_on == "environment" && !row->settings.finetune) continue;  // a baseline has no fine-tune subject
    Accumulator& a = groups[{SettingsKey(row->settings), evaluated_on}];
    a.settings = row->settings;
    a.evaluated_on = evaluated_on;
    a.runs[id.first].push_back(row);
  }
  std::vector<GroupSummary> summaries;
  auto summarize = [&](const Accumulator& a) {
    GroupSummary g;
    g.settings = a.settings;
    g.evaluated_on = a.evaluated_on;
    std::vector<double> mae, r2;
    std::array<double, 4> output_mae{}, output_r2{};
    for (const auto& [key, run_rows] : a.runs) {
      if (!run_rows.front()->ok()) {
        ++g.skipped_runs;
        const std::string& reason = run_rows.front()->note;
        if (std::find(g.skip_reasons.begin(), g.skip_reasons.end(), reason) == g.skip_reasons.end()) {
          g.skip_reasons.push_back(reason);
        }
        continue;
      }
      double run_mae = 0.0, run_r2 = 0.0;
      bool degenerate = false;
      for (const RunRow* row : run_rows) {
        run_mae += row->mean_mae / run_rows.size();
        run_r2 += row->mean_r2 / run_rows.size();
        for (int k = 0; k < 4; ++k) {
          output_mae[k] += row->mae[k] / run_rows.size();
          output_r2[k] += row->r2[k] / run_rows.size();
        }
        degenerate |= row->degenerate;
      }
      mae.push_back(run_mae);
      r2.push_back(run_r2);
      g.degenerate_runs += degenerate;
    }
    g.runs = static_cast<int>(mae.size());
    if (g.runs > 0) {
      g.mae = report::MeanConfidenceInterval(mae);
      g.r2 = report::MeanConfidenceInterval(r2);
      for (int k = 0; k < 4; ++k) {
        g.output_mae[k] = output_mae[k] / g.runs;
        g.output_r2[k] = output_r2[k] / g.runs;
      }
    }
    summaries.push_back(std::move(g));
  };
  // The grid's order first, then anything else found in the rows.
  std::set<std::pair<std::string, std::string>> done;
  for (const RunSettings& s : experiment.grid) {
    for (const char* on : {"subject", "environment"}) {
      const auto id = std::make_pair(SettingsKey(s), std::string(on));
      const auto it = groups.find(id);
      if (it != groups.end() && done.insert(id).second) summarize(it->second);
    }
  }
  for (const auto& [id, a] : groups) {
    if (done.insert(id).second) summarize(a);
  }
  return summaries;
}

void WriteSummaries(const Experiment& experiment, const std::vector<RunRow>& rows, const std::string& dir,
                    std::ostream& log) {
  const std::vector<GroupSummary> groups = Summarize(experiment, rows);
  const std::string csv_path = (fs::path(dir) / "summary.csv").string();
  WriteSummaryCsv(groups, csv_path);
  log << "wrote " << csv_path << "\n";
  Output out;
  out.markdown = "# " + std::string(ToString(experiment.kind)) + ": " + experiment.title + "\n\n";
  std::set<std::string> models;
  std::set<int> epochs, folds, subjects;
  std::set<uint64_t> seeds;
  for (const RunRow& row : rows) {
    models.insert(row.context.model);
    if (row.settings.finetune) epochs.insert(row.settings.epochs);
    folds.insert(row.context.fold);
    subjects.insert(row.context.subject);
    seeds.insert(row.context.seed);
  }
  std::string epoch_list;
  for (int e : epochs) epoch_list += (epoch_list.empty() ? "" : ", ") + std::to_string(e);
  std::string model_list;
  for (const std::string& m : models) model_list += (model_list.empty() ? "" : ", ") + m;
  out.markdown += "Models: " + model_list + "; " + (seeds.size() > 1 ? std::to_string(seeds.size()) + " seeds x " : "") +
                  std::to_string(subjects.size()) + " subject(s) x " + std::to_string(folds.size()) + " fold(s); " +
                  (epochs.empty() ? std::string("-") : epoch_list) + " epochs. Values: mean ± 95% confidence interval (Student's t) over runs; MAE is the mean over "
                  "x, y, z [m] and phi [rad].\n\n";
  if (const GroupSummary* b = SimBaseline(groups); b != nullptr && b->runs > 0) {
    out.markdown += "Baseline (sim-pretrained, no fine-tuning): MAE " + MaeCell(b) + ", R² " +
                    FormatMeanInterval(100.0 * b->r2.mean, 100.0 * b->r2.half_width, 1) + " %.\n\n";
  }
  for (const SkippedSetting& skip : experiment.skipped) {
    out.markdown += "- not run: " + skip.settings.Describe() + ": " + skip.reason + "\n";
  }
  if (!experiment.skipped.empty()) out.markdown += "\n";
  switch (experiment.kind) {
    case ExperimentKind::kTable1: Table1(groups, rows, dir, out, log); break;
    case ExperimentKind::kSetSize: SetSize(groups, dir, out, log); break;
    case ExperimentKind::kMethods: Methods(groups, dir, out, log); break;
    case ExperimentKind::kLosses: Losses(groups, dir, out, log); break;
    case ExperimentKind::kTable2: Table2(groups, dir, out, log); break;
    case ExperimentKind::kSweep: Sweep(groups, dir, out, log); break;
  }
  AllSettingsTable(groups, out);
  const std::string md_path = (fs::path(dir) / "summary.md").string();
  WriteFileAtomically(md_path, out.markdown, Overwrite::kYes);
  log << "wrote " << md_path << "\n";
}

}  // namespace nanotune::experiments
