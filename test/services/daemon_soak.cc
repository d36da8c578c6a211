// The soak benchmark as CI runs it (`nanotune bench daemon --soak --seconds 60`): 48 Hz
// frames, 100 Hz odometry and a fine-tune, with a hostile mix on the bus. Not a timed
// assertion: no frame may be dropped and every hostile kind must have been rejected
// under its cause; the latency and memory figures are printed, not checked.
#include <filesystem>
#include <fstream>
#include <iostream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "test/common/cli_runner.h"
#include "test/services/daemon_test_util.h"

namespace nanotune::services {
namespace {

#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

TEST(DaemonSoak, SixtySecondsOnAHostileBusDropNothingAndRejectEveryHostileKind) {
  // No drop at 48 Hz is a property of the optimised build (scripts/sanitize.sh runs the
  // suite with ASan, a few times slower, beside other tests).
  if (kSanitized) GTEST_SKIP() << "not under AddressSanitizer";
  ASSERT_TRUE(std::filesystem::exists(testing_cli::NanotuneBinary())) << testing_cli::NanotuneBinary() << " is missing";
  const std::string dir = testing::FreshDir("soak");
  ASSERT_EQ(testing_cli::RunNanotune("bench daemon --soak --seconds 60 --method bn", dir + "/soak.json",
                                     dir + "/soak.log"),
            0)
      << "see " << dir << "/soak.log";
  std::ifstream in(dir + "/soak.json");
  const nlohmann::json report = nlohmann::json::parse(in);
  std::cerr << report.dump(2) << "\n";
  EXPECT_EQ(report["frames_sent"].get<int64_t>(), 60 * 48);
  EXPECT_EQ(report["dropped_frames"].get<int64_t>(), 0);
  EXPECT_TRUE(report["finetune_running_throughout"].get<bool>());
  for (const char* kind : {"forged", "replayed", "oversized", "far_future", "nan"}) {
    EXPECT_GT(report["hostile_sent"].value(kind, int64_t{0}), 0) << kind;
    EXPECT_TRUE(report["hostile_rejected"].value(kind, false)) << kind;
  }
}

}  // namespace
}  // namespace nanotune::services
