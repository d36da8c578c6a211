#include "core/util/csv.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <unistd.h>

namespace nanotune::report {
namespace {

namespace fs = std::filesystem;

TEST(CsvTest, FieldsAreQuotedOnlyWhenNeeded) {
  EXPECT_EQ(CsvField("plain"), "plain");
  EXPECT_EQ(CsvField(""), "");
  EXPECT_EQ(CsvField("a,b"), "\"a,b\"");
  EXPECT_EQ(CsvField("say \"hi\""), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(CsvField("two\nlines"), "\"two\nlines\"");
  EXPECT_EQ(CsvLine({"x", "1,5", ""}), "x,\"1,5\",\n");
}

TEST(CsvTest, RoundTripOfAwkwardFields) {
  const CsvRow header = {"name", "note", "value"};
  const CsvRow row = {"t32+sc, dt 2", "he said \"no\"\nthen left", ""};
  const CsvTable table = ParseCsv(CsvLine(header) + CsvLine(row));
  ASSERT_EQ(table.rows.size(), 1u);
  EXPECT_EQ(table.header, header);
  EXPECT_EQ(table.rows[0], row);
  EXPECT_EQ(table.dropped_lines, 0);
  EXPECT_EQ(table.Column("value"), 2);
  EXPECT_THROW(table.Column("missing"), std::invalid_argument);
}

TEST(CsvTest, LinesCutShortAreDropped) {
  // A complete row, then a write interrupted inside a quoted field.
  EXPECT_EQ(ParseCsv("a,b\n1,2\n3,\"unfinished").dropped_lines, 1);
  EXPECT_EQ(ParseCsv("a,b\n1,2\n3,\"unfinished").rows.size(), 1u);
  // A row without its final newline, and a row with too few fields.
  EXPECT_EQ(ParseCsv("a,b\n1,2\n3,4").rows.size(), 1u);
  EXPECT_EQ(ParseCsv("a,b\n1\n1,2\n").rows.size(), 1u);
  EXPECT_EQ(ParseCsv("a,b\r\n1,2\r\n").rows.size(), 1u);  // CRLF
}

TEST(CsvTest, AtomicWriteAndAppend) {
  const fs::path dir = fs::temp_directory_path() / ("nanotune_csv_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string path = (dir / "t.csv").string();
  CsvTable written;
  written.header = {"k", "v"};
  written.rows = {{"a", "1"}};
  WriteCsvAtomically(path, written);
  AppendCsvRows(path, {{"b", "2,5"}, {"c", "3"}});
  const CsvTable table = ReadCsv(path);
  ASSERT_EQ(table.rows.size(), 3u);
  EXPECT_EQ(table.rows[1], (CsvRow{"b", "2,5"}));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  EXPECT_THROW(ReadCsv((dir / "missing.csv").string()), std::runtime_error);
  fs::remove_all(dir);
}

// A complete line with the wrong field count is told apart from a last line cut short,
// and every row knows the line it starts on (a quoted field may span two).
TEST(CsvTest, WrongWidthLinesAndRowLinesAreNumberedFromTheHeader) {
  const CsvTable table = ParseCsv("a,b\n1,2\n3\n\"x\ny\",4\n5,6");
  ASSERT_EQ(table.rows.size(), 2u);
  EXPECT_EQ(table.rows[1], (CsvRow{"x\ny", "4"}));
  EXPECT_EQ(table.row_lines, (std::vector<int>{2, 4}));
  EXPECT_EQ(table.wrong_width_lines, (std::vector<int>{3}));
  EXPECT_EQ(table.dropped_lines, 2);  // line 3 and the unterminated "5,6"
}

}  // namespace
}  // namespace nanotune::report
