#include "core/report/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <set>
#include <stdexcept>
#include <string_view>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/util/atomic_file.h"

namespace nanotune::report {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kBlack(30, 30, 30);
const cv::Scalar kAxisGray(90, 90, 90);
const cv::Scalar kGridGray(232, 232, 232);
const cv::Scalar kBaselineGray(150, 150, 150);
const cv::Scalar kWhite(255, 255, 255);

// Tableau 10 (BGR).
const cv::Scalar kPalette[] = {
    {180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214}, {189, 103, 148},
    {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23},
};

cv::Scalar SeriesColor(const PlotSeries& series, size_t position) {
  const size_t index = series.color_index >= 0 ? static_cast<size_t>(series.color_index) : position;
  return kPalette[index % std::size(kPalette)];
}

cv::Size TextSize(const std::string& text, double scale, int thickness = 1) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, thickness, &baseline);
}

enum class HAlign { kLeft, kCenter, kRight };

// Text with its vertical centre at `y`.
void PutText(cv::Mat& image, const std::string& text, int x, int y, double scale, const cv::Scalar& color,
             HAlign align = HAlign::kLeft, int thickness = 1) {
  const cv::Size size = TextSize(text, scale, thickness);
  int left = x;
  if (align == HAlign::kCenter) left = x - size.width / 2;
  if (align == HAlign::kRight) left = x - size.width;
  cv::putText(image, text, {left, y + size.height / 2}, kFont, scale, color, thickness, cv::LINE_AA);
}

// Text rotated by 90 degrees (reading bottom to top) centred at (x, y).
void PutVerticalText(cv::Mat& image, const std::string& text, int x, int y, double scale,
                     const cv::Scalar& color) {
  const cv::Size size = TextSize(text, scale);
  cv::Mat patch(size.height + 10, size.width + 4, image.type(), kWhite);
  cv::putText(patch, text, {2, size.height + 3}, kFont, scale, color, 1, cv::LINE_AA);
  cv::Mat rotated;
  cv::rotate(patch, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  const cv::Rect target(x - rotated.cols / 2, y - rotated.rows / 2, rotated.cols, rotated.rows);
  const cv::Rect clipped = target & cv::Rect(0, 0, image.cols, image.rows);
  if (clipped.area() == 0) return;
  rotated(cv::Rect(clipped.x - target.x, clipped.y - target.y, clipped.width, clipped.height))
      .copyTo(image(clipped));
}

std::string TickLabel(double value, double step) {
  char buffer[32];
  // As many decimals as the step needs (0.25 -> 2, 0.5 -> 1, 20 -> 0).
  int digits = 0;
  while (digits < 6) {
    const double scaled = step * std::pow(10.0, digits);
    if (std::abs(scaled - std::round(scaled)) < 1e-6 * std::max(1.0, scaled)) break;
    ++digits;
  }
  if (std::abs(value) < step * 1e-6) value = 0.0;
  std::snprintf(buffer, sizeof(buffer), "%.*f", digits, value);
  return buffer;
}

std::string XTickLabel(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%g", value);
  return buffer;
}

void DashedLine(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& color, int thickness,
                double dash = 10.0, double gap = 6.0) {
  const cv::Point2d d = b - a;
  const double length = std::hypot(d.x, d.y);
  if (length <= 0.0) return;
  const cv::Point2d unit = d * (1.0 / length);
  for (double s = 0.0; s < length; s += dash + gap) {
    const double e = std::min(length, s + dash);
    cv::line(image, a + unit * s, a + unit * e, color, thickness, cv::LINE_AA);
  }
}

// 8 sub-pixel bits for smooth anti-aliased polylines.
constexpr int kShift = 3;
cv::Point Fixed(cv::Point2d p) {
  return {static_cast<int>(std::lround(p.x * (1 << kShift))), static_cast<int>(std::lround(p.y * (1 << kShift)))};
}

void Line(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& color, int thickness) {
  cv::line(image, Fixed(a), Fixed(b), color, thickness, cv::LINE_AA, kShift);
}

void Marker(cv::Mat& image, cv::Point2d p, const cv::Scalar& color, int radius = 5) {
  cv::circle(image, Fixed(p), radius << kShift, color, cv::FILLED, cv::LINE_AA, kShift);
  cv::circle(image, Fixed(p), radius << kShift, kWhite, 1, cv::LINE_AA, kShift);
}

// Solid or dashed at the width of a series line, so that a legend sample looks like its line.
void SeriesStroke(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& color, bool dashed,
                  double dash = 10.0, double gap = 6.0) {
  if (dashed) {
    DashedLine(image, a, b, color, 2, dash, gap);
  } else {
    Line(image, a, b, color, 2);
  }
}

void HorizontalLine(cv::Mat& image, const cv::Rect& plot, double y, const cv::Scalar& color, int thickness) {
  Line(image, {double(plot.x), y}, {double(plot.x + plot.width), y}, color, thickness);
}

// Every figure type puts its title at the same place and size.
void PutTitle(cv::Mat& image, const std::string& title) {
  if (!title.empty()) PutText(image, title, image.cols / 2, 28, 0.7, kBlack, HAlign::kCenter);
}

// ---- Line plot.

// Extent of the finite points and of their finite intervals, in data units.
struct DataExtent {
  double x_min = std::numeric_limits<double>::infinity();
  double x_max = -std::numeric_limits<double>::infinity();
  double y_min = std::numeric_limits<double>::infinity();
  double y_max = -std::numeric_limits<double>::infinity();
  std::set<double> distinct_x;
};

// Validates while measuring, as both walk the same points; throws as DrawLinePlot documents.
DataExtent MeasureSeries(std::span<const PlotSeries> series, const LinePlotOptions& options) {
  DataExtent extent;
  for (const PlotSeries& s : series) {
    if (s.y.size() != s.x.size() || (!s.lower.empty() && s.lower.size() != s.x.size()) ||
        (!s.upper.empty() && s.upper.size() != s.x.size()) || s.lower.size() != s.upper.size()) {
      throw std::invalid_argument("plot series '" + s.name + "' has x, y and interval vectors of different lengths");
    }
    for (size_t k = 0; k < s.x.size(); ++k) {
      if (!std::isfinite(s.x[k]) || !std::isfinite(s.y[k])) continue;
      if (options.log2_x && !(s.x[k] > 0.0)) {
        throw std::invalid_argument("plot series '" + s.name + "' has x <= 0 on a log axis");
      }
      extent.x_min = std::min(extent.x_min, s.x[k]);
      extent.x_max = std::max(extent.x_max, s.x[k]);
      extent.distinct_x.insert(s.x[k]);
      extent.y_min = std::min(extent.y_min, s.y[k]);
      extent.y_max = std::max(extent.y_max, s.y[k]);
      if (!s.lower.empty() && std::isfinite(s.lower[k]) && std::isfinite(s.upper[k])) {
        extent.y_min = std::min(extent.y_min, s.lower[k]);
        extent.y_max = std::max(extent.y_max, s.upper[k]);
      }
    }
  }
  if (!std::isfinite(extent.x_min)) throw std::invalid_argument("plot '" + options.title + "' has no finite point");
  if (options.baseline) {
    extent.y_min = std::min(extent.y_min, *options.baseline);
    extent.y_max = std::max(extent.y_max, *options.baseline);
  }
  return extent;
}

// The plot rectangle and the mapping of data onto its pixels. x is mapped through u, its
// value on the axis scale (log2 x on a log axis).
struct Frame {
  cv::Rect plot;
  bool log2_x = false;
  double u_min = 0.0, u_max = 1.0;
  double y_min = 0.0, y_max = 1.0;

  double U(double x) const { return log2_x ? std::log2(x) : x; }
  double Column(double x) const { return plot.x + (U(x) - u_min) / (u_max - u_min) * plot.width; }
  double Row(double y) const { return plot.y + plot.height - (y - y_min) / (y_max - y_min) * plot.height; }
};

// Margins for the tick and axis labels, the title and the note when present, and the legend
// when it stands beside the plot (`legend_beside_width` > 0).
cv::Rect PlotArea(const LinePlotOptions& options, int legend_beside_width) {
  const int left = 92, right = legend_beside_width > 0 ? legend_beside_width + 36 : 28;
  const int top = options.title.empty() ? 24 : 58;
  const int bottom = options.note.empty() ? 74 : 96;
  return cv::Rect(left, top, options.width - left - right, options.height - top - bottom);
}

// Padded so that no mark sits on the frame; an empty range is widened first, so that a single
// x or a constant y still gets a scale.
Frame FitFrame(const DataExtent& extent, bool log2_x, const cv::Rect& plot) {
  Frame frame{plot, log2_x};
  frame.u_min = frame.U(extent.x_min);
  frame.u_max = frame.U(extent.x_max);
  if (frame.u_max - frame.u_min < 1e-12) {
    frame.u_min -= 0.5;
    frame.u_max += 0.5;
  }
  const double u_pad = 0.05 * (frame.u_max - frame.u_min);
  frame.u_min -= u_pad;
  frame.u_max += u_pad;
  frame.y_min = extent.y_min;
  frame.y_max = extent.y_max;
  if (frame.y_max - frame.y_min < 1e-12) {
    frame.y_min -= 0.5 * std::max(1e-3, std::abs(frame.y_min));
    frame.y_max += 0.5 * std::max(1e-3, std::abs(frame.y_max));
  }
  const double y_pad = 0.08 * (frame.y_max - frame.y_min);
  frame.y_min -= y_pad;
  frame.y_max += y_pad;
  return frame;
}

// A few distinct x (set sizes, rates) are labelled as they are; many get nice ticks, at
// powers of two on a log axis.
std::vector<double> XTicks(const LinePlotOptions& options, const std::set<double>& distinct_x, const Frame& frame) {
  if (!options.x_ticks.empty()) return options.x_ticks;
  if (distinct_x.size() <= 12) return std::vector<double>(distinct_x.begin(), distinct_x.end());
  if (!options.log2_x) return NiceTicks(frame.u_min, frame.u_max, 8);
  std::vector<double> ticks;
  for (double e = std::ceil(frame.u_min); e <= frame.u_max; e += 1.0) ticks.push_back(std::exp2(e));
  return ticks;
}

// Ticks beyond the frame (explicit x ticks need not lie within the data) are left out.
void DrawGridAndTicks(cv::Mat& image, const Frame& frame, const std::vector<double>& x_ticks) {
  const cv::Rect& plot = frame.plot;
  const std::vector<double> y_ticks = NiceTicks(frame.y_min, frame.y_max, 8);
  const double y_step = y_ticks.size() > 1 ? y_ticks[1] - y_ticks[0] : 1.0;
  for (double t : y_ticks) {
    const double y = frame.Row(t);
    if (y < plot.y - 0.5 || y > plot.y + plot.height + 0.5) continue;
    HorizontalLine(image, plot, y, kGridGray, 1);
    Line(image, {double(plot.x - 5), y}, {double(plot.x), y}, kAxisGray, 1);
    PutText(image, TickLabel(t, y_step), plot.x - 10, static_cast<int>(std::lround(y)), 0.5, kBlack, HAlign::kRight);
  }
  for (double t : x_ticks) {
    if (frame.log2_x && !(t > 0.0)) continue;
    const double x = frame.Column(t);
    if (x < plot.x - 0.5 || x > plot.x + plot.width + 0.5) continue;
    Line(image, {x, double(plot.y)}, {x, double(plot.y + plot.height)}, kGridGray, 1);
    Line(image, {x, double(plot.y + plot.height)}, {x, double(plot.y + plot.height + 5)}, kAxisGray, 1);
    PutText(image, XTickLabel(t), static_cast<int>(std::lround(x)), plot.y + plot.height + 18, 0.5, kBlack,
            HAlign::kCenter);
  }
  cv::rectangle(image, plot, kAxisGray, 1, cv::LINE_AA);
}

// Pixels by which series `position` of `count` is shifted along x: error bars of series
// sharing an x would otherwise hide each other.
double DodgeOffset(size_t position, size_t count, const LinePlotOptions& options) {
  const bool dodge = options.interval == IntervalStyle::kErrorBars && options.dodge_px > 0.0;
  return dodge ? (position - 0.5 * (count - 1.0)) * options.dodge_px : 0.0;
}

// An interval needs no y: a point without a mean still has its spread shown.
std::vector<size_t> PointsWithInterval(const PlotSeries& line) {
  std::vector<size_t> points;
  for (size_t k = 0; k < line.x.size(); ++k) {
    if (std::isfinite(line.x[k]) && std::isfinite(line.lower[k]) && std::isfinite(line.upper[k])) points.push_back(k);
  }
  return points;
}

// Translucent, so that overlapping bands and the grid under them stay visible.
void DrawBand(cv::Mat& image, const Frame& frame, const PlotSeries& line, const std::vector<size_t>& points,
              const cv::Scalar& color) {
  cv::Mat clip = image(frame.plot);
  const cv::Point2d origin(frame.plot.x, frame.plot.y);
  std::vector<cv::Point> polygon;
  for (size_t k : points) {
    polygon.push_back(Fixed(cv::Point2d(frame.Column(line.x[k]), frame.Row(line.upper[k])) - origin));
  }
  for (auto it = points.rbegin(); it != points.rend(); ++it) {
    polygon.push_back(Fixed(cv::Point2d(frame.Column(line.x[*it]), frame.Row(line.lower[*it])) - origin));
  }
  cv::Mat overlay = clip.clone();
  cv::fillPoly(overlay, std::vector<std::vector<cv::Point>>{polygon}, color, cv::LINE_AA, kShift);
  cv::addWeighted(overlay, 0.18, clip, 0.82, 0.0, clip);
}

void DrawErrorBars(cv::Mat& image, const Frame& frame, const PlotSeries& line, const std::vector<size_t>& points,
                   const cv::Scalar& color, double offset) {
  for (size_t k : points) {
    const double x = frame.Column(line.x[k]) + offset;
    const double lower = frame.Row(line.lower[k]), upper = frame.Row(line.upper[k]);
    Line(image, {x, lower}, {x, upper}, color, 2);
    Line(image, {x - 5, lower}, {x + 5, lower}, color, 2);
    Line(image, {x - 5, upper}, {x + 5, upper}, color, 2);
  }
}

// All intervals go under every line, so that no interval hides a line.
void DrawIntervals(cv::Mat& image, const Frame& frame, std::span<const PlotSeries> series,
                   const LinePlotOptions& options) {
  for (size_t s = 0; s < series.size(); ++s) {
    const PlotSeries& line = series[s];
    if (line.lower.empty()) continue;
    const std::vector<size_t> points = PointsWithInterval(line);
    const cv::Scalar color = SeriesColor(line, s);
    // A band needs two points; a lone interval is shown as a bar.
    if (options.interval == IntervalStyle::kBand && points.size() >= 2) {
      DrawBand(image, frame, line, points, color);
    } else {
      DrawErrorBars(image, frame, line, points, color, DodgeOffset(s, series.size(), options));
    }
  }
}

// A missing point breaks the line: bridging it would draw a value nobody measured.
void DrawSeriesLine(cv::Mat& image, const Frame& frame, const PlotSeries& line, const cv::Scalar& color,
                    double offset) {
  std::optional<cv::Point2d> previous;
  for (size_t k = 0; k < line.x.size(); ++k) {
    if (!std::isfinite(line.x[k]) || !std::isfinite(line.y[k])) {
      previous.reset();
      continue;
    }
    const cv::Point2d p(frame.Column(line.x[k]) + offset, frame.Row(line.y[k]));
    if (previous) SeriesStroke(image, *previous, p, color, line.dashed);
    previous = p;
  }
}

// Appends the pixel boxes of the points and of their intervals to `occupied`, for the legend
// to avoid (a point counts even when it has no marker drawn).
void DrawMarkers(cv::Mat& image, const Frame& frame, const PlotSeries& line, const cv::Scalar& color, double offset,
                 bool labels_above, std::vector<cv::Rect>* occupied) {
  for (size_t k = 0; k < line.x.size(); ++k) {
    if (!std::isfinite(line.x[k]) || !std::isfinite(line.y[k])) continue;
    const cv::Point2d p(frame.Column(line.x[k]) + offset, frame.Row(line.y[k]));
    if (line.markers) Marker(image, p, color);
    occupied->emplace_back(static_cast<int>(p.x) - 6, static_cast<int>(p.y) - 6, 12, 12);
    if (k < line.point_labels.size() && !line.point_labels[k].empty()) {
      const int dy = labels_above ? -13 : 14;
      PutText(image, line.point_labels[k], static_cast<int>(p.x) + 7, static_cast<int>(p.y) + dy, 0.4, color);
    }
    if (!line.lower.empty() && std::isfinite(line.lower[k]) && std::isfinite(line.upper[k])) {
      const int y0 = static_cast<int>(frame.Row(line.upper[k])), y1 = static_cast<int>(frame.Row(line.lower[k]));
      occupied->emplace_back(static_cast<int>(p.x) - 4, y0, 8, std::max(1, y1 - y0));
    }
  }
}

// Each series' markers go over its own line only: a later line may cross an earlier marker.
// Returns the boxes the marks occupy, for placing the legend.
std::vector<cv::Rect> DrawSeries(cv::Mat& image, const Frame& frame, std::span<const PlotSeries> series,
                                 const LinePlotOptions& options) {
  std::vector<cv::Rect> occupied;
  for (size_t s = 0; s < series.size(); ++s) {
    const cv::Scalar color = SeriesColor(series[s], s);
    const double offset = DodgeOffset(s, series.size(), options);
    DrawSeriesLine(image, frame, series[s], color, offset);
    // Alternate series label above and below their markers, so that labels of
    // lines meeting at a point do not overprint each other.
    DrawMarkers(image, frame, series[s], color, offset, s % 2 == 0, &occupied);
  }
  return occupied;
}

constexpr double kLegendTextScale = 0.5;
constexpr int kLegendRow = 24;  // pixels per entry

struct LegendEntry {
  std::string name;
  cv::Scalar color;
  bool dashed;
  bool marker;
};

std::vector<LegendEntry> LegendEntries(std::span<const PlotSeries> series, const LinePlotOptions& options) {
  std::vector<LegendEntry> entries;
  for (size_t s = 0; s < series.size(); ++s) {
    entries.push_back({series[s].name, SeriesColor(series[s], s), series[s].dashed, series[s].markers});
  }
  if (options.baseline) entries.push_back({options.baseline_label, kBaselineGray, false, false});
  return entries;
}

cv::Size LegendSize(const std::vector<LegendEntry>& entries) {
  int text_width = 0;
  for (const LegendEntry& e : entries) text_width = std::max(text_width, TextSize(e.name, kLegendTextScale).width);
  return cv::Size(text_width + 62, static_cast<int>(entries.size()) * kLegendRow + 12);
}

struct LegendPlace {
  cv::Rect box;
  bool covers_a_mark = false;
};

// The plot corner that covers the fewest marks. Touching a mark at all costs extra, so that
// a corner clear of marks wins over one that grazes a few; crossing the baseline costs a
// little.
LegendPlace LegendCorner(const Frame& frame, cv::Size box, const std::vector<cv::Rect>& occupied,
                         const LinePlotOptions& options) {
  const cv::Rect& plot = frame.plot;
  const int margin = 10;
  const cv::Point corners[] = {
      {plot.x + plot.width - box.width - margin, plot.y + margin},
      {plot.x + margin, plot.y + margin},
      {plot.x + plot.width - box.width - margin, plot.y + plot.height - box.height - margin},
      {plot.x + margin, plot.y + plot.height - box.height - margin},
  };
  LegendPlace best;
  long best_cost = std::numeric_limits<long>::max();
  for (const cv::Point& corner : corners) {
    const cv::Rect candidate(corner, box);
    long cost = 0;
    bool covers = false;
    for (const cv::Rect& r : occupied) {
      const int area = (candidate & r).area();
      cost += area + 40 * (area > 0);
      covers |= area > 0;
    }
    if (options.baseline) {
      const int y = static_cast<int>(frame.Row(*options.baseline));
      if (y >= candidate.y && y <= candidate.y + candidate.height) cost += 20;
    }
    if (cost < best_cost) {
      best_cost = cost;
      best = {candidate, covers};
    }
  }
  return best;
}

// Nearly opaque: what lies under an inside legend stays faintly visible.
void DrawLegend(cv::Mat& image, const std::vector<LegendEntry>& entries, const cv::Rect& box) {
  cv::Mat legend = image(box);
  cv::Mat white(legend.size(), legend.type(), kWhite);
  cv::addWeighted(white, 0.88, legend, 0.12, 0.0, legend);
  cv::rectangle(image, box, cv::Scalar(200, 200, 200), 1, cv::LINE_AA);
  for (size_t k = 0; k < entries.size(); ++k) {
    const int y = box.y + 6 + kLegendRow / 2 + static_cast<int>(k) * kLegendRow;
    const cv::Point2d a(box.x + 10, y), b(box.x + 44, y);
    // Shorter dashes than on the plot, so that the short sample still shows several.
    SeriesStroke(image, a, b, entries[k].color, entries[k].dashed, 8.0, 5.0);
    if (entries[k].marker) Marker(image, (a + b) * 0.5, entries[k].color);
    PutText(image, entries[k].name, box.x + 52, y, kLegendTextScale, kBlack);
  }
}

void DrawLabels(cv::Mat& image, const cv::Rect& plot, const LinePlotOptions& options) {
  PutTitle(image, options.title);
  if (!options.x_label.empty()) {
    PutText(image, options.x_label, plot.x + plot.width / 2, plot.y + plot.height + 46, 0.6, kBlack, HAlign::kCenter);
  }
  if (!options.y_label.empty()) PutVerticalText(image, options.y_label, 22, plot.y + plot.height / 2, 0.6, kBlack);
  if (!options.note.empty()) PutText(image, options.note, plot.x, options.height - 16, 0.42, kAxisGray);
}

}  // namespace

std::vector<double> NiceTicks(double low, double high, int target) {
  if (!(high > low)) return {low};
  const double raw = (high - low) / std::max(1, target);
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = magnitude;
  for (double factor : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    step = factor * magnitude;
    if (step >= raw) break;
  }
  std::vector<double> ticks;
  const long first = std::lround(std::ceil(low / step - 1e-9));
  const long last = std::lround(std::floor(high / step + 1e-9));
  for (long k = first; k <= last; ++k) ticks.push_back(k * step + 0.0);  // + 0.0: no "-0"
  return ticks;
}

cv::Mat DrawLinePlot(std::span<const PlotSeries> series, const LinePlotOptions& options) {
  const DataExtent extent = MeasureSeries(series, options);
  // The legend is sized before the layout: beside the plot, its width sets the right margin.
  const std::vector<LegendEntry> legend = LegendEntries(series, options);
  const cv::Size legend_size = LegendSize(legend);
  const bool legend_beside = options.legend_outside && !legend.empty();
  const Frame frame = FitFrame(extent, options.log2_x, PlotArea(options, legend_beside ? legend_size.width : 0));

  cv::Mat image(options.height, options.width, CV_8UC3, kWhite);
  DrawGridAndTicks(image, frame, XTicks(options, extent.distinct_x, frame));
  if (options.baseline) HorizontalLine(image, frame.plot, frame.Row(*options.baseline), kBaselineGray, 2);
  DrawIntervals(image, frame, series, options);
  const std::vector<cv::Rect> occupied = DrawSeries(image, frame, series, options);
  if (legend_beside) {
    DrawLegend(image, legend, {frame.plot.x + frame.plot.width + 16, frame.plot.y, legend_size.width, legend_size.height});
  } else if (!legend.empty()) {
    const LegendPlace corner = LegendCorner(frame, legend_size, occupied, options);
    // Every corner would hide a point or an interval: lay the figure out again with the
    // legend beside, when the plot keeps at least half the width that way.
    if (corner.covers_a_mark && PlotArea(options, legend_size.width).width >= options.width / 2) {
      LinePlotOptions beside = options;
      beside.legend_outside = true;
      return DrawLinePlot(series, beside);
    }
    DrawLegend(image, legend, corner.box);
  }
  DrawLabels(image, frame.plot, options);
  return image;
}

cv::Mat DrawHeatmap(const std::vector<std::string>& row_labels, const std::vector<std::string>& column_labels,
                    const std::vector<std::vector<double>>& values, const HeatmapOptions& options) {
  if (values.size() != row_labels.size()) {
    throw std::invalid_argument("heatmap has " + std::to_string(values.size()) + " value rows for " +
                                std::to_string(row_labels.size()) + " row labels");
  }
  for (const auto& row : values) {
    if (row.size() != column_labels.size()) {
      throw std::invalid_argument("heatmap row has " + std::to_string(row.size()) + " values for " +
                                  std::to_string(column_labels.size()) + " columns");
    }
  }
  if (!(options.value_max > options.value_min)) throw std::invalid_argument("heatmap value_max must exceed value_min");
  const int rows = static_cast<int>(row_labels.size());
  const int columns = static_cast<int>(column_labels.size());
  int label_width = 0;
  for (const auto& label : row_labels) label_width = std::max(label_width, TextSize(label, 0.55).width);
  const int left = 60 + label_width + 14;
  const int top = options.title.empty() ? 72 : 112;
  const int bar_width = 22, bar_gap = 28, bar_labels = 70;
  const int width = left + columns * options.cell_width + bar_gap + bar_width + bar_labels;
  const int height = top + rows * options.cell_height + 30;
  cv::Mat image(height, width, CV_8UC3, kWhite);

  // Colour of a value: the viridis map of OpenCV on a one-pixel image.
  auto color_of = [&](double value) {
    const double u = std::clamp((value - options.value_min) / (options.value_max - options.value_min), 0.0, 1.0);
    cv::Mat gray(1, 1, CV_8UC1, cv::Scalar(std::lround(u * 255.0)));
    cv::Mat colored;
    cv::applyColorMap(gray, colored, cv::COLORMAP_VIRIDIS);
    const cv::Vec3b c = colored.at<cv::Vec3b>(0, 0);
    return cv::Scalar(c[0], c[1], c[2]);
  };
  char buffer[64];
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < columns; ++c) {
      const cv::Rect cell(left + c * options.cell_width, top + r * options.cell_height, options.cell_width,
                          options.cell_height);
      const double value = values[r][c];
      const bool missing = !std::isfinite(value);
      const cv::Scalar fill = missing ? cv::Scalar(225, 225, 225) : color_of(value);
      cv::rectangle(image, cell, fill, cv::FILLED);
      cv::rectangle(image, cell, kWhite, 2);
      const double luminance = 0.114 * fill[0] + 0.587 * fill[1] + 0.299 * fill[2];
      const cv::Scalar ink = luminance > 140 ? kBlack : kWhite;
      if (missing) {
        std::snprintf(buffer, sizeof(buffer), "-");
      } else {
        std::snprintf(buffer, sizeof(buffer), "%.*f", options.digits, value);
      }
      PutText(image, buffer, cell.x + cell.width / 2, cell.y + cell.height / 2, 0.7, ink, HAlign::kCenter, 2);
    }
    PutText(image, row_labels[r], left - 10, top + r * options.cell_height + options.cell_height / 2, 0.55, kBlack,
            HAlign::kRight);
  }
  for (int c = 0; c < columns; ++c) {
    PutText(image, column_labels[c], left + c * options.cell_width + options.cell_width / 2, top - 14, 0.55, kBlack,
            HAlign::kCenter);
  }
  if (!options.column_title.empty()) {
    PutText(image, options.column_title, left + columns * options.cell_width / 2, top - 42, 0.6, kBlack,
            HAlign::kCenter);
  }
  if (!options.row_title.empty()) {
    PutVerticalText(image, options.row_title, 22, top + rows * options.cell_height / 2, 0.6, kBlack);
  }
  PutTitle(image, options.title);

  // Colour bar with ticks.
  const int bar_x = left + columns * options.cell_width + bar_gap;
  const int bar_top = top, bar_height = rows * options.cell_height;
  for (int y = 0; y < bar_height; ++y) {
    const double value = options.value_max - (options.value_max - options.value_min) * (y + 0.5) / bar_height;
    cv::line(image, {bar_x, bar_top + y}, {bar_x + bar_width - 1, bar_top + y}, color_of(value));
  }
  cv::rectangle(image, cv::Rect(bar_x, bar_top, bar_width, bar_height), kAxisGray, 1);
  const std::vector<double> ticks = NiceTicks(options.value_min, options.value_max, 7);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : 1.0;
  for (double t : ticks) {
    const int y = bar_top + static_cast<int>(std::lround((options.value_max - t) /
                                                          (options.value_max - options.value_min) * bar_height));
    cv::line(image, {bar_x + bar_width, y}, {bar_x + bar_width + 4, y}, kAxisGray, 1);
    PutText(image, TickLabel(t, step), bar_x + bar_width + 8, y, 0.45, kBlack);
  }
  if (!options.unit.empty()) PutText(image, options.unit, bar_x + bar_width / 2, top - 26, 0.5, kBlack, HAlign::kCenter);
  return image;
}

void WritePng(const std::string& path, const cv::Mat& image) {
  // Encoded in memory and written through AtomicFile, so a full disk never leaves a
  // truncated figure where a previous one was.
  std::vector<uint8_t> png;
  bool ok = false;
  try {
    ok = cv::imencode(".png", image, png);
  } catch (const cv::Exception& error) {
    throw std::runtime_error("cannot write " + path + ": " + error.what());
  }
  if (!ok) throw std::runtime_error("cannot write " + path + ": PNG encoding failed");
  WriteFileAtomically(path, std::string_view(reinterpret_cast<const char*>(png.data()), png.size()), Overwrite::kYes);
}

}  // namespace nanotune::report
