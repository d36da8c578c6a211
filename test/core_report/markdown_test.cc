#include "core/report/markdown.h"

#include <cmath>

#include <gtest/gtest.h>

namespace nanotune::report {
namespace {

TEST(MarkdownTest, PaddedTableWithAlignment) {
  MarkdownTable table;
  table.header = {"method", "MAE"};
  table.align = {Align::kLeft, Align::kRight};
  table.rows = {{"all", "0.27"}, {"bn|x", "0.361"}};
  EXPECT_EQ(table.ToString(),
            "| method |   MAE |\n"
            "| ------ | ----: |\n"
            "| all    |  0.27 |\n"
            "| bn\\|x  | 0.361 |\n");
}

TEST(MarkdownTest, RowOfTheWrongWidthThrows) {
  MarkdownTable table;
  table.header = {"a", "b"};
  table.rows = {{"1"}};
  EXPECT_THROW(table.ToString(), std::invalid_argument);
}

TEST(MarkdownTest, NumbersAndIntervals) {
  EXPECT_EQ(FormatNumber(0.2749), "0.275");
  EXPECT_EQ(FormatNumber(std::nan("")), "-");
  EXPECT_EQ(FormatMeanInterval(0.271, 0.0344), "0.271 ± 0.034");
  EXPECT_EQ(FormatMeanInterval(57.44, 3.0, 1), "57.4 ± 3.0");
  // "±" is one column wide: the padded cells line up.
  MarkdownTable table;
  table.header = {"v"};
  table.rows = {{"1 ± 2"}, {"10000"}};
  EXPECT_EQ(table.ToString(), "| v     |\n| ----- |\n| 1 ± 2 |\n| 10000 |\n");
}

}  // namespace
}  // namespace nanotune::report
