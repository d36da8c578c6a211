#pragma once
// Paper-style figures drawn with OpenCV: line plots of a metric over a setting, with
// 95% intervals as shaded bands or error bars, a legend and a gray baseline; and a
// heatmap with the value printed in each cell (the R^2 matrix). White background,
// anti-aliased lines, a colour-blind-safe palette (Tableau 10).

#include <optional>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace nanotune::report {

struct PlotSeries {
  std::string name;                 // legend entry
  std::vector<double> x;
  std::vector<double> y;
  std::vector<double> lower;        // interval per point; empty: no interval
  std::vector<double> upper;
  std::vector<std::string> point_labels;  // optional text beside each marker (e.g. "64 s")
  bool dashed = false;
  bool markers = true;
  int color_index = -1;  // palette entry; -1: the series' position
};

enum class IntervalStyle { kBand, kErrorBars };

struct LinePlotOptions {
  std::string title;
  std::string x_label;
  std::string y_label;
  int width = 960;
  int height = 620;
  bool log2_x = false;                 // a log2 axis (set sizes 16..512)
  std::vector<double> x_ticks;         // empty: the distinct x of the series (<= 12) or nice ticks
  std::optional<double> baseline;      // gray horizontal line
  std::string baseline_label = "no fine-tuning";
  IntervalStyle interval = IntervalStyle::kBand;
  // Error bars only: series k is shifted by (k - (n - 1) / 2) * dodge_px pixels along x,
  // so that the bars of series sharing an x do not hide each other.
  double dodge_px = 0.0;
  std::string note;                    // small text under the plot (e.g. the run count)
  // Legend right of the plot (for many or long entries). Without it the legend goes in the
  // plot corner clear of every point and interval, or beside the plot when no corner is
  // (and the plot keeps half the width).
  bool legend_outside = false;
};

// Throws std::invalid_argument for series whose x, y (and interval) lengths differ,
// no finite point at all, or non-positive x on a log axis.
cv::Mat DrawLinePlot(std::span<const PlotSeries> series, const LinePlotOptions& options);

struct HeatmapOptions {
  std::string title;
  std::string row_title;      // e.g. "fine-tune subject"
  std::string column_title;   // e.g. "test subject"
  int cell_width = 130;
  int cell_height = 70;
  double value_min = 0.0;     // colour scale limits (values are clamped)
  double value_max = 100.0;
  int digits = 1;             // decimals printed in the cells
  std::string unit;           // appended to the colour bar's title, e.g. "%"
};

// values[r][c] for rows x columns; NaN cells are drawn gray with "-". Throws
// std::invalid_argument when the shape does not match the labels.
cv::Mat DrawHeatmap(const std::vector<std::string>& row_labels, const std::vector<std::string>& column_labels,
                    const std::vector<std::vector<double>>& values, const HeatmapOptions& options);

// Writes a PNG; throws std::runtime_error naming the path when it fails.
void WritePng(const std::string& path, const cv::Mat& image);

// Tick values covering [low, high] at a 1/2/5 x 10^k step, about `target` of them.
std::vector<double> NiceTicks(double low, double high, int target = 6);

}  // namespace nanotune::report
