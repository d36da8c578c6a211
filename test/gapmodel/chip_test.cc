#include "gapmodel/chip.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <unistd.h>

#include "gapmodel/run_inputs.h"

namespace nanotune::gapmodel {
namespace {

// The paper's SoC table (Table I) and the AI-deck's memories (Section III).
TEST(ChipTest, BuiltinChipsMatchThePaper) {
  const Chip gap8 = BuiltinChip("gap8");
  EXPECT_EQ(gap8.cluster_cores, 8);
  EXPECT_EQ(gap8.fabric_controller_cores, 1);
  EXPECT_FALSE(gap8.has_fpu());
  EXPECT_DOUBLE_EQ(gap8.cluster_clock_hz, 175e6);
  EXPECT_EQ(gap8.l1_bytes, 64 * 1024);
  EXPECT_EQ(gap8.l2_bytes, 512 * 1024);
  EXPECT_EQ(gap8.dram_bytes, 8 * 1024 * 1024);
  EXPECT_EQ(gap8.flash_bytes, 64 * 1024 * 1024);
  EXPECT_DOUBLE_EQ(gap8.power_watts, 0.096);
  EXPECT_DOUBLE_EQ(gap8.flight_seconds, 7 * 60);

  const Chip gap9 = BuiltinChip("gap9");
  EXPECT_EQ(gap9.cluster_cores, 9);
  EXPECT_EQ(gap9.fpus, 4);
  EXPECT_DOUBLE_EQ(gap9.cluster_clock_hz, 370e6);
  EXPECT_EQ(gap9.l1_bytes, 128 * 1024);
  EXPECT_EQ(gap9.l2_bytes, 1536 * 1024);
  EXPECT_DOUBLE_EQ(gap9.power_watts, 0.066);
  // 380 mAh at 3.7 V.
  EXPECT_NEAR(gap9.battery_joules, 0.380 * 3.7 * 3600, 1e-9);
}

TEST(ChipTest, UnknownBuiltinNamesTheValue) {
  try {
    BuiltinChip("gap7");
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gap7"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("gap8"), std::string::npos);
  }
}

class ChipFileTest : public ::testing::Test {
 protected:
  std::string Write(const std::string& name, const std::string& text) {
    const auto path =
        std::filesystem::temp_directory_path() / ("nanotune_chip_test_" + std::to_string(::getpid()) + "_" + name);
    std::ofstream(path) << text;
    paths_.push_back(path);
    return path.string();
  }
  void TearDown() override {
    for (const auto& p : paths_) std::filesystem::remove(p);
  }
  // Throws from LoadChipFile and returns the message.
  static std::string ErrorOf(const std::string& path) {
    try {
      LoadChipFile(path);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  }
  std::vector<std::filesystem::path> paths_;
};

const char* kUserChip = R"({
  "name": "mychip", "cluster_cores": 4, "fabric_controller_cores": 1, "fpus": 4,
  "cluster_clock_mhz": 200, "l1_bytes": 32768, "l2_bytes": 262144,
  "dram_bytes": 4194304, "flash_bytes": 16777216, "power_mw": 50,
  "platform": {"flight_seconds": 300, "battery_mah": 250, "battery_volts": 3.7},
  "mac_per_cycle": {"forward": 2.0, "input_grad": 1.5, "weight_grad": 1.0}
})";

TEST_F(ChipFileTest, UserChipLoads) {
  const Chip chip = LoadChipFile(Write("ok.json", kUserChip));
  EXPECT_EQ(chip.name, "mychip");
  EXPECT_EQ(chip.cluster_cores, 4);
  EXPECT_DOUBLE_EQ(chip.cluster_clock_hz, 200e6);
  ASSERT_TRUE(chip.mac_per_cycle.has_value());
  EXPECT_DOUBLE_EQ(chip.mac_per_cycle->input_grad, 1.5);
}

TEST_F(ChipFileTest, MalformedJsonNamesTheFile) {
  const std::string path = Write("broken.json", "{\"name\": \"x\", ");
  const std::string error = ErrorOf(path);
  EXPECT_NE(error.find(path), std::string::npos) << error;
  EXPECT_NE(error.find("not valid JSON"), std::string::npos) << error;
}

TEST_F(ChipFileTest, MissingFieldNamesFileAndField) {
  std::string text = kUserChip;
  text.replace(text.find("\"l2_bytes\": 262144,"), std::string("\"l2_bytes\": 262144,").size(), "");
  const std::string path = Write("missing.json", text);
  const std::string error = ErrorOf(path);
  EXPECT_NE(error.find(path), std::string::npos) << error;
  EXPECT_NE(error.find("'l2_bytes' is missing"), std::string::npos) << error;
}

TEST_F(ChipFileTest, BadNestedFieldIsNamedWithItsPath) {
  std::string text = kUserChip;
  text.replace(text.find("\"battery_volts\": 3.7"), std::string("\"battery_volts\": 3.7").size(),
               "\"battery_volts\": \"high\"");
  const std::string error = ErrorOf(Write("badtype.json", text));
  EXPECT_NE(error.find("'platform.battery_volts' must be a number > 0"), std::string::npos) << error;
}

TEST_F(ChipFileTest, NegativeSizeIsRejected) {
  std::string text = kUserChip;
  text.replace(text.find("\"l1_bytes\": 32768"), std::string("\"l1_bytes\": 32768").size(), "\"l1_bytes\": -1");
  const std::string error = ErrorOf(Write("negative.json", text));
  EXPECT_NE(error.find("'l1_bytes' must be an integer >= 0"), std::string::npos) << error;
}

TEST_F(ChipFileTest, UnreadableFile) {
  const std::string error = ErrorOf("/nonexistent/chip.json");
  EXPECT_NE(error.find("/nonexistent/chip.json"), std::string::npos) << error;
}

TEST_F(ChipFileTest, ResolveChipWithDramOverride) {
  EXPECT_EQ(ResolveChip("gap8", "", "4MiB").dram_bytes, 4 * 1024 * 1024);
  EXPECT_EQ(ResolveChip("", "", "").name, "gap9");
  EXPECT_EQ(ResolveChip("", Write("resolve.json", kUserChip), "").name, "mychip");
  EXPECT_THROW(ResolveChip("gap8", Write("both.json", kUserChip), ""), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::gapmodel
