#include "gapmodel/units.h"

#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace nanotune::gapmodel {
namespace {

std::string ErrorOf(void (*f)()) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(UnitsTest, ParseBytes) {
  EXPECT_EQ(ParseBytes("8MiB"), 8 * 1024 * 1024);
  EXPECT_EQ(ParseBytes("512kB"), 512'000);
  EXPECT_EQ(ParseBytes("64 KiB"), 65'536);
  EXPECT_EQ(ParseBytes("1.5MB"), 1'500'000);
  EXPECT_EQ(ParseBytes("4096"), 4096);
  EXPECT_EQ(ParseBytes("0B"), 0);
}

TEST(UnitsTest, ParseBytesErrorsNameTheValue) {
  EXPECT_NE(ErrorOf([] { ParseBytes("8 furlongs"); }).find("'8 furlongs'"), std::string::npos);
  EXPECT_NE(ErrorOf([] { ParseBytes("8 furlongs"); }).find("unknown unit"), std::string::npos);
  EXPECT_NE(ErrorOf([] { ParseBytes("MiB"); }).find("expected a number"), std::string::npos);
  EXPECT_NE(ErrorOf([] { ParseBytes("-1MiB"); }).find("negative"), std::string::npos);
  EXPECT_NE(ErrorOf([] { ParseBytes("0.5B"); }).find("whole number"), std::string::npos);
}

TEST(UnitsTest, ParseDuration) {
  EXPECT_DOUBLE_EQ(ParseDuration("60s"), 60);
  EXPECT_DOUBLE_EQ(ParseDuration("2min"), 120);
  EXPECT_DOUBLE_EQ(ParseDuration("1.5h"), 5400);
  EXPECT_DOUBLE_EQ(ParseDuration("250ms"), 0.25);
  EXPECT_DOUBLE_EQ(ParseDuration("90"), 90);
  EXPECT_NE(ErrorOf([] { ParseDuration("soon"); }).find("'soon'"), std::string::npos);
  EXPECT_NE(ErrorOf([] { ParseDuration("3 fortnights"); }).find("unknown unit"), std::string::npos);
}

TEST(UnitsTest, Formatting) {
  EXPECT_EQ(FormatByteCount(1234567), "1,234,567 B");
  EXPECT_EQ(FormatByteCount(999), "999 B");
  EXPECT_EQ(FormatByteCount(1000), "1,000 B");
  EXPECT_EQ(FormatBytesShort(8 * 1024 * 1024), "8.00 MiB");
  EXPECT_EQ(FormatClock(123), "2:03");
  EXPECT_EQ(FormatClock(86 * 60 + 51), "86:51");
}

}  // namespace
}  // namespace nanotune::gapmodel
