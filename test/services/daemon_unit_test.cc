// The daemon as a system service (packaging/): the systemd unit passes
// `systemd-analyze verify` with no complaint, and the example daemon.json is read by
// the daemon and holds its documented defaults.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include <gtest/gtest.h>

#include "test/common/cli_runner.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

TEST(DaemonUnit, TheSystemdUnitVerifiesWithoutAComplaint) {
  if (std::system("command -v systemd-analyze > /dev/null 2>&1") != 0) {
    GTEST_SKIP() << "systemd-analyze is missing (scripts/install_deps.sh installs systemd)";
  }
  ASSERT_TRUE(std::filesystem::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary();
  const std::string dir = testing::FreshDir("unit");
  // The installed unit runs /usr/bin/nanotune; verify checks that the command exists.
  std::string unit = Slurp(std::string(NANOTUNE_SOURCE_DIR) + "/packaging/nanotune-daemon.service");
  ASSERT_NE(unit.find("ExecStart=/usr/bin/nanotune daemon"), std::string::npos);
  unit.replace(unit.find("/usr/bin/nanotune"), 17, testing_cli::NanotuneBinary().string());
  for (const char* required : {"StateDirectory=nanotune", "User=nanotune", "Restart=on-failure",
                               "NoNewPrivileges=yes", "ProtectSystem=strict", "--key-file"}) {
    EXPECT_NE(unit.find(required), std::string::npos) << required;
  }
  const std::string path = dir + "/nanotune-daemon.service";
  std::ofstream(path) << unit;
  const std::string command = "systemd-analyze verify '" + path + "' 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
  ASSERT_TRUE(pipe);
  std::string out;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe.get())) out.append(buffer, n);
  const int status = pclose(pipe.release());
  EXPECT_EQ(status, 0) << out;
  EXPECT_EQ(out, "");  // a bad value is only a warning: none may be printed
}

TEST(DaemonUnit, TheExampleSettingsAreReadAndHoldTheDefaults) {
  DaemonOptions read;
  ReadDaemonSettings(std::string(NANOTUNE_SOURCE_DIR) + "/packaging/daemon.json", &read);
  const DaemonOptions defaults;
  EXPECT_EQ(read.health.threshold, defaults.health.threshold);
  EXPECT_EQ(read.health.dt_s, defaults.health.dt_s);
  EXPECT_EQ(read.health.window_pairs, defaults.health.window_pairs);
  EXPECT_EQ(read.health.min_pairs, defaults.health.min_pairs);
  EXPECT_EQ(read.command_window_us, defaults.command_window_us);
  EXPECT_EQ(read.frame_queue, defaults.frame_queue);
  EXPECT_EQ(read.max_nonces, defaults.max_nonces);
  EXPECT_EQ(read.max_collect_duration_s, defaults.max_collect_duration_s);
  EXPECT_EQ(read.min_free_disk_mb, defaults.min_free_disk_mb);
  EXPECT_EQ(read.bus_reconnect_s, defaults.bus_reconnect_s);
  EXPECT_EQ(read.auto_collect, defaults.auto_collect);
  EXPECT_EQ(read.auto_collect_options.duration_s, defaults.auto_collect_options.duration_s);
}

// lcm-spy finds message types with LCM's own class discoverer: every type of
// lcm_types/ must be in nanotune-msgs.jar for it.
TEST(DaemonUnit, LcmSpyFindsEveryMessageTypeInTheJar) {
  const std::string jar = std::string(NANOTUNE_BINARY_DIR) + "/lcm_types/nanotune-msgs.jar";
  if (!std::filesystem::exists(jar)) GTEST_SKIP() << jar << " was not built (no JDK)";
  const std::string command =
      "CLASSPATH=/usr/share/java/lcm.jar:'" + jar + "' java lcm.util.ClassDiscoverer 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
  ASSERT_TRUE(pipe);
  std::string out;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe.get())) out.append(buffer, n);
  int types = 0;
  for (const auto& entry : std::filesystem::directory_iterator(std::string(NANOTUNE_SOURCE_DIR) + "/lcm_types")) {
    if (entry.path().extension() != ".lcm") continue;
    ++types;
    EXPECT_NE(out.find("class nanotune_msgs." + entry.path().stem().string()), std::string::npos)
        << entry.path().stem() << " is not found by lcm-spy's discoverer";
  }
  EXPECT_GE(types, 7);
}

}  // namespace
}  // namespace nanotune::services
