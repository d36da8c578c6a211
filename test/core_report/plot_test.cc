#include "core/report/plot.h"

#include <sys/resource.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

namespace nanotune::report {
namespace {

namespace fs = std::filesystem;

// Pixels that are not (near) white.
int InkPixels(const cv::Mat& image) {
  int ink = 0;
  for (int r = 0; r < image.rows; ++r) {
    for (int c = 0; c < image.cols; ++c) {
      const cv::Vec3b p = image.at<cv::Vec3b>(r, c);
      ink += p[0] < 240 || p[1] < 240 || p[2] < 240;
    }
  }
  return ink;
}

// Pixels within `tolerance` of a BGR colour.
int PixelsNear(const cv::Mat& image, cv::Vec3b color, int tolerance = 12) {
  int count = 0;
  for (int r = 0; r < image.rows; ++r) {
    for (int c = 0; c < image.cols; ++c) {
      const cv::Vec3b p = image.at<cv::Vec3b>(r, c);
      count += std::abs(p[0] - color[0]) <= tolerance && std::abs(p[1] - color[1]) <= tolerance &&
               std::abs(p[2] - color[2]) <= tolerance;
    }
  }
  return count;
}

PlotSeries Make(std::string name, std::vector<double> x, std::vector<double> y, std::vector<double> lower = {},
                std::vector<double> upper = {}) {
  PlotSeries s;
  s.name = std::move(name);
  s.x = std::move(x);
  s.y = std::move(y);
  s.lower = std::move(lower);
  s.upper = std::move(upper);
  return s;
}

std::vector<PlotSeries> TwoSeries() {
  PlotSeries a = Make("4 Hz", {16, 64, 256, 512}, {0.5, 0.4, 0.33, 0.3}, {0.45, 0.36, 0.3, 0.27}, {0.55, 0.44, 0.36, 0.33});
  PlotSeries b = Make("1 Hz", {16, 64, 128}, {0.48, 0.37, 0.34});
  b.dashed = true;
  return {a, b};
}

TEST(PlotTest, LinePlotHasTheRequestedSizeAndDrawsEverySeries) {
  LinePlotOptions options;
  options.title = "MAE vs set size";
  options.x_label = "frames";
  options.y_label = "MAE";
  options.log2_x = true;
  options.baseline = 0.61;
  options.width = 800;
  options.height = 500;
  const cv::Mat image = DrawLinePlot(TwoSeries(), options);
  EXPECT_EQ(image.cols, 800);
  EXPECT_EQ(image.rows, 500);
  EXPECT_EQ(image.type(), CV_8UC3);
  const int total = image.rows * image.cols;
  EXPECT_GT(InkPixels(image), total / 100);  // axes, text, lines
  EXPECT_LT(InkPixels(image), total / 2);    // mostly white, like a paper figure
  EXPECT_GT(PixelsNear(image, {180, 119, 31}), 100);  // first palette colour (blue)
  EXPECT_GT(PixelsNear(image, {14, 127, 255}), 50);   // second (orange)
  EXPECT_GT(PixelsNear(image, {150, 150, 150}, 4), 200);  // the gray baseline across the plot
}

TEST(PlotTest, WritesAPngOfThatSize) {
  const fs::path dir = fs::temp_directory_path() / ("nanotune_plot_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "plot.png").string();
  LinePlotOptions options;
  options.interval = IntervalStyle::kErrorBars;
  WritePng(path, DrawLinePlot(TwoSeries(), options));
  const cv::Mat back = cv::imread(path, cv::IMREAD_COLOR);
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.cols, options.width);
  EXPECT_EQ(back.rows, options.height);
  EXPECT_THROW(WritePng((dir / "no_such_dir" / "x.png").string(), back), std::runtime_error);
  fs::remove_all(dir);
}

// A figure is encoded in memory and written through AtomicFile: when the write fails (a
// full disk, here a file size limit below the PNG's size, with SIGXFSZ ignored so that
// write() fails with EFBIG) the previous figure is kept whole and nothing else is left.
TEST(PlotTest, AFailedWriteKeepsThePreviousFigureWhole) {
  const fs::path dir = fs::temp_directory_path() / ("nanotune_plot_fail_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string path = (dir / "plot.png").string();
  LinePlotOptions options;
  WritePng(path, DrawLinePlot(TwoSeries(), options));
  const auto bytes_of = [](const std::string& file) {
    std::ifstream in(file, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  const std::string before = bytes_of(path);
  ASSERT_GT(before.size(), 4096u);
  options.interval = IntervalStyle::kErrorBars;  // another figure
  rlimit saved{};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  const auto previous_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = saved;
  small.rlim_cur = 4096;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  EXPECT_THROW(WritePng(path, DrawLinePlot(TwoSeries(), options)), std::runtime_error);
  ::setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous_handler);
  EXPECT_EQ(bytes_of(path), before);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
  fs::remove_all(dir);
}

// Mean column of the pixels near a colour in the middle third of the image (away
// from the legend, which sits in a corner).
double MeanColumn(const cv::Mat& image, cv::Vec3b color) {
  double sum = 0.0;
  int count = 0;
  for (int r = 0; r < image.rows; ++r) {
    for (int c = image.cols / 3; c < 2 * image.cols / 3; ++c) {
      const cv::Vec3b p = image.at<cv::Vec3b>(r, c);
      if (std::abs(p[0] - color[0]) <= 12 && std::abs(p[1] - color[1]) <= 12 && std::abs(p[2] - color[2]) <= 12) {
        sum += c;
        ++count;
      }
    }
  }
  return count > 0 ? sum / count : -1.0;
}

TEST(PlotTest, DodgedErrorBarsSitSideBySide) {
  // Two one-point series at the same x: dodged by 30 px they are 30 px apart, with the
  // pair centred on the x position.
  const std::vector<PlotSeries> series = {Make("a", {1.0}, {0.5}, {0.4}, {0.6}), Make("b", {1.0}, {0.5}, {0.3}, {0.7})};
  LinePlotOptions options;
  options.interval = IntervalStyle::kErrorBars;
  const cv::Mat together = DrawLinePlot(series, options);
  EXPECT_NEAR(MeanColumn(together, {180, 119, 31}), MeanColumn(together, {14, 127, 255}), 1.0);
  options.dodge_px = 30.0;
  const cv::Mat apart = DrawLinePlot(series, options);
  const double a = MeanColumn(apart, {180, 119, 31}), b = MeanColumn(apart, {14, 127, 255});
  EXPECT_NEAR(b - a, 30.0, 2.0);
  EXPECT_NEAR(0.5 * (a + b), MeanColumn(together, {180, 119, 31}), 2.0);
}

// Points in all four corners of the data: any corner's legend would hide one, so the
// figure is the one laid out with the legend beside the plot; where a corner is clear,
// the legend stays inside.
TEST(PlotTest, ALegendThatWouldHideAPointInEveryCornerGoesBesideThePlot) {
  PlotSeries rising = Make("rising", {0.0, 1.0}, {0.0, 1.0}), falling = Make("falling", {0.0, 1.0}, {1.0, 0.0});
  const std::vector<PlotSeries> corners = {rising, falling};
  LinePlotOptions inside, beside;
  beside.legend_outside = true;
  EXPECT_EQ(cv::norm(DrawLinePlot(corners, inside), DrawLinePlot(corners, beside), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(DrawLinePlot(TwoSeries(), inside), DrawLinePlot(TwoSeries(), beside), cv::NORM_INF), 0.0);
}

TEST(PlotTest, BadSeriesThrow) {
  PlotSeries bad = Make("bad", {1, 2}, {0.1});
  EXPECT_THROW(DrawLinePlot(std::vector<PlotSeries>{bad}, {}), std::invalid_argument);
  PlotSeries zero = Make("zero", {0, 2}, {0.1, 0.2});
  LinePlotOptions log;
  log.log2_x = true;
  EXPECT_THROW(DrawLinePlot(std::vector<PlotSeries>{zero}, log), std::invalid_argument);
  EXPECT_THROW(DrawLinePlot(std::vector<PlotSeries>{}, {}), std::invalid_argument);
}

TEST(PlotTest, HeatmapColoursCellsByValue) {
  HeatmapOptions options;
  options.title = "R2";
  const std::vector<std::vector<double>> values = {{90.0, 10.0}, {std::nan(""), 50.0}};
  const cv::Mat image = DrawHeatmap({"FT subject1", "FT subject2"}, {"subject1", "subject2"}, values, options);
  EXPECT_GE(image.cols, 2 * options.cell_width);
  EXPECT_GE(image.rows, 2 * options.cell_height);
  // Viridis: high values yellow (B low, R high), low values purple (B high, R low).
  EXPECT_GT(PixelsNear(image, {37, 231, 253}, 30) + PixelsNear(image, {36, 221, 189}, 30), 1000);
  EXPECT_GT(PixelsNear(image, {120, 40, 70}, 40), 1000);
  EXPECT_GT(PixelsNear(image, {225, 225, 225}, 2), 1000);  // the empty cell
  EXPECT_THROW(DrawHeatmap({"a"}, {"b"}, values, options), std::invalid_argument);
}

TEST(PlotTest, NiceTicksUseRoundSteps) {
  const std::vector<double> unit = NiceTicks(0.0, 1.0, 5);
  ASSERT_EQ(unit.size(), 6u);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(unit[k], 0.2 * k, 1e-12);
  EXPECT_FALSE(std::signbit(unit[0]));
  const std::vector<double> ticks = NiceTicks(0.23, 0.61, 6);
  ASSERT_FALSE(ticks.empty());
  // Range 0.38 / 6 = 0.063 per tick: the next round step is 0.1.
  EXPECT_NEAR(ticks.front(), 0.3, 1e-12);
  EXPECT_NEAR(ticks[1] - ticks[0], 0.1, 1e-12);
  EXPECT_NEAR(ticks.back(), 0.6, 1e-12);
}

}  // namespace
}  // namespace nanotune::report
