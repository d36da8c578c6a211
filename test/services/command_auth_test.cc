// Command authentication: OpenSSL's HMAC against RFC 4231, and every forged, stale
// or replayed command rejected.
#include <sys/stat.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <unistd.h>

#include "services/command_auth.h"

namespace nanotune::services {
namespace {

std::string Hex(const std::vector<uint8_t>& bytes) {
  std::string out;
  char buf[3];
  for (uint8_t b : bytes) {
    std::snprintf(buf, sizeof buf, "%02x", b);
    out += buf;
  }
  return out;
}

TEST(CommandAuth, HmacMatchesRfc4231TestCase2) {
  const std::string data = "what do ya want for nothing?";
  EXPECT_EQ(Hex(HmacSha256("Jefe", std::vector<uint8_t>(data.begin(), data.end()))),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  // FIPS 180-2: SHA-256("abc").
  EXPECT_EQ(Sha256Hex("abc", 3), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

nanotune_msgs::daemon_command_t Command(int64_t utime, const std::string& key) {
  nanotune_msgs::daemon_command_t command{};
  command.utime = utime;
  command.nonce = RandomNonce();
  command.command = "collect";
  command.args_json = R"({"duration_s": 10})";
  SignCommand(command, key);
  return command;
}

TEST(CommandAuth, ForgedStaleReplayedAndUnsignedCommandsAreRejected) {
  const std::string key = "0123456789abcdef0123456789abcdef";
  CommandVerifier verifier({.key = key, .window_us = 30'000'000});
  const int64_t now = 1'700'000'000'000'000;
  const auto good = Command(now, key);
  EXPECT_EQ(good.tag_size, 32);
  EXPECT_FALSE(verifier.Verify(good, now + 1000));
  EXPECT_EQ(verifier.Verify(good, now + 2000), RejectCause::kReplayed);

  auto tampered = Command(now, key);
  tampered.args_json = R"({"duration_s": 11})";
  EXPECT_EQ(verifier.Verify(tampered, now), RejectCause::kBadTag);
  auto retimed = Command(now, key);
  retimed.utime += 1;
  EXPECT_EQ(verifier.Verify(retimed, now), RejectCause::kBadTag);
  EXPECT_EQ(verifier.Verify(Command(now, "another key of sixteen+ bytes"), now), RejectCause::kBadTag);

  EXPECT_EQ(verifier.Verify(Command(now - 31'000'000, key), now), RejectCause::kStale);
  EXPECT_EQ(verifier.Verify(Command(now + 31'000'000, key), now), RejectCause::kStale);
  EXPECT_FALSE(verifier.Verify(Command(now - 29'000'000, key), now));

  auto unsigned_command = Command(now, key);
  unsigned_command.tag_size = 0;
  unsigned_command.tag.clear();
  EXPECT_EQ(verifier.Verify(unsigned_command, now), RejectCause::kUnsigned);

  CommandVerifier insecure({.key = std::nullopt, .window_us = 30'000'000});
  EXPECT_TRUE(insecure.insecure());
  EXPECT_FALSE(insecure.Verify(unsigned_command, now));
  EXPECT_EQ(insecure.Verify(unsigned_command, now), RejectCause::kReplayed);
}

TEST(CommandAuth, KeyFileMustBeOwnerOnlyAndLongEnough) {
  const std::string path = ::testing::TempDir() + "/nanotune_key_test_" + std::to_string(::getpid());
  std::filesystem::remove(path);
  { std::ofstream(path) << "0123456789abcdef0123\n"; }
  chmod(path.c_str(), 0644);
  EXPECT_THROW(LoadCommandKey(path), std::runtime_error);
  chmod(path.c_str(), 0600);
  EXPECT_EQ(LoadCommandKey(path), "0123456789abcdef0123");
  { std::ofstream(path) << "short\n"; }
  EXPECT_THROW(LoadCommandKey(path), std::runtime_error);
  EXPECT_THROW(LoadCommandKey(path + ".missing"), std::runtime_error);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace nanotune::services
