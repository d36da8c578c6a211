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

TEST(CommandAuth, AKeyPathThatIsNotARegularFileIsRefusedWithoutBlocking) {
  const std::string path = ::testing::TempDir() + "/nanotune_key_fifo_" + std::to_string(::getpid());
  std::filesystem::remove(path);
  ASSERT_EQ(mkfifo(path.c_str(), 0600), 0);  // owner-only: only the descriptor's type gives it away
  try {
    LoadCommandKey(path);
    ADD_FAILURE() << "a FIFO was taken as a key file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not a regular file"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
}

std::string StatePath(const std::string& name) {
  const std::string path = ::testing::TempDir() + "/nanotune_nonces_" + name + "_" + std::to_string(::getpid());
  std::filesystem::remove(path);
  return path;
}

TEST(CommandAuth, ARestartedVerifierRefusesWhatItsPredecessorTook) {
  const std::string key = "0123456789abcdef0123456789abcdef";
  const std::string path = StatePath("restart");
  const int64_t now = 1'700'000'000'000'000;
  const auto taken = Command(now, key);
  {
    CommandVerifier first({.key = key, .state_path = path}, now);
    EXPECT_FALSE(first.Verify(taken, now));
  }
  CommandVerifier second({.key = key, .state_path = path}, now + 1000);
  EXPECT_EQ(second.Verify(taken, now + 2000), RejectCause::kReplayed);
  EXPECT_FALSE(second.Verify(Command(now, key), now + 2000));  // a new command still passes

  // A state file that cannot be parsed: what ran before is unknown, so commands sent
  // before this start are refused, later ones taken.
  { std::ofstream(path, std::ios::trunc) << "{ not json"; }
  CommandVerifier third({.key = key, .state_path = path}, now + 5000);
  EXPECT_EQ(third.Verify(Command(now + 4000, key), now + 6000), RejectCause::kStale);
  EXPECT_FALSE(third.Verify(Command(now + 5001, key), now + 6000));
  std::filesystem::remove(path);
}

TEST(CommandAuth, NoncesAreBoundedByCountAndForgettingLetsNoReplayIn) {
  const std::string key = "0123456789abcdef0123456789abcdef";
  CommandVerifier verifier({.key = key, .max_nonces = 4});
  const int64_t now = 1'700'000'000'000'000;
  std::vector<nanotune_msgs::daemon_command_t> taken;
  for (int k = 0; k < 10; ++k) {
    taken.push_back(Command(now + k, key));
    EXPECT_FALSE(verifier.Verify(taken.back(), now + 100)) << k;
  }
  EXPECT_EQ(verifier.remembered(), 4u);
  EXPECT_EQ(verifier.floor_utime(), now + 5);  // the newest of the six let go
  for (int k = 0; k < 10; ++k) EXPECT_TRUE(verifier.Verify(taken[k], now + 100).has_value()) << k;
  EXPECT_EQ(verifier.Verify(Command(now + 3, key), now + 100), RejectCause::kStale);  // may have been one of them
  EXPECT_FALSE(verifier.Verify(Command(now + 11, key), now + 100));
}

TEST(CommandAuth, AnswersVerifyUnderTheKeyOnly) {
  const std::string key = "0123456789abcdef0123456789abcdef";
  nanotune_msgs::daemon_answer_t answer{};
  answer.utime = 5;
  answer.nonce = RandomNonce();
  answer.command = "collect";
  answer.state = "done";
  answer.message = "collected";
  answer.payload_json = "{}";
  EXPECT_FALSE(AnswerVerifies(answer, key));           // unsigned, to a signed client
  EXPECT_TRUE(AnswerVerifies(answer, std::nullopt));   // unsigned, to an --insecure client
  SignAnswer(answer, key);
  EXPECT_EQ(answer.tag_size, 32);
  EXPECT_TRUE(AnswerVerifies(answer, key));
  EXPECT_FALSE(AnswerVerifies(answer, std::nullopt));
  EXPECT_FALSE(AnswerVerifies(answer, key + "x"));
  auto changed = answer;
  changed.state = "rejected";
  EXPECT_FALSE(AnswerVerifies(changed, key));
  // A command signed under the key is not an answer: the fingerprints differ.
  nanotune_msgs::daemon_command_t command = Command(5, key);
  changed = answer;
  changed.tag = command.tag;
  EXPECT_FALSE(AnswerVerifies(changed, key));
}

TEST(CommandAuth, UrlsThatReachBeyondThisHost) {
  for (const char* local : {"memq://", "udpm://239.255.76.67:7667", "udpm://239.255.76.67:7667?ttl=0",
                            "udpm://239.255.76.67:7667?recv_buf_size=100000&ttl=0", "tcpq://127.0.0.1:7700",
                            "tcpq://localhost:7700", "file:///tmp/log?mode=w"}) {
    EXPECT_FALSE(LcmUrlReachesBeyondHost(local)) << local;
  }
  for (const char* remote : {"udpm://239.255.76.67:7667?ttl=1", "udpm://239.255.76.67:7667?recv_buf_size=1&ttl=2",
                             "tcpq://192.168.4.2:7700", "tcpq://ground.local:7700", "tcpq://1270.0.0.1:7700",
                             "mpudpm://239.255.76.67:7667", ""}) {
    EXPECT_TRUE(LcmUrlReachesBeyondHost(remote)) << remote;
  }
}

}  // namespace
}  // namespace nanotune::services
