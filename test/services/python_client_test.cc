// The Python client (services/python/nanotune_client.py) signs commands the daemon's
// verifier accepts: the script runs under python3 with the lcm-gen bindings, and its
// encoded command is checked here by services/command_auth.h. (The script's
// transport needs the pip-only `lcm` module and is not exercised.)
#include <cstdio>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "services/command_auth.h"

namespace nanotune::services {
namespace {

constexpr char kClientKey[] = "0123456789abcdef-python-client";

// Runs `code` under python3 with the client and the lcm-gen bindings importable and
// `args` as its sys.argv[1:] (quoted by the caller); returns what it printed.
std::string RunPython(const std::string& code, const std::string& args) {
  const std::string script = "import sys; sys.path[:0] = ['" NANOTUNE_SOURCE_DIR "/services/python', '" NANOTUNE_BINARY_DIR
                             "/lcm_types/lcm_gen/python']; import nanotune_client as c; " + code;
  const std::string command = "python3 -c \"" + script + "\" " + args + " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
  if (!pipe) return "";
  std::string out;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe.get())) out.append(buffer, n);
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

// The hex of the command the script's signed_command() encodes; key "" = unsigned.
std::string PythonCommandHex(const std::string& key) {
  return RunPython("key = sys.argv[1].encode() or None; "
                   "print(c.signed_command('collect', {'duration_s': 10}, key).encode().hex())",
                   "'" + key + "'");
}

nanotune_msgs::daemon_command_t Decode(const std::string& hex) {
  std::vector<uint8_t> bytes;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) bytes.push_back(std::stoi(hex.substr(i, 2), nullptr, 16));
  nanotune_msgs::daemon_command_t command{};
  if (command.decode(bytes.data(), 0, static_cast<int>(bytes.size())) != static_cast<int>(bytes.size())) {
    ADD_FAILURE() << "not a daemon_command_t: " << hex;
  }
  return command;
}

TEST(PythonClient, ItsSignedCommandPassesTheDaemonsVerifier) {
  const std::string hex = PythonCommandHex(kClientKey);
  ASSERT_EQ(hex.find_first_not_of("0123456789abcdef"), std::string::npos) << "python3 said: " << hex;
  nanotune_msgs::daemon_command_t command = Decode(hex);
  EXPECT_EQ(command.command, "collect");
  EXPECT_EQ(command.tag_size, 32);
  CommandVerifier verifier({.key = kClientKey});
  EXPECT_EQ(verifier.Verify(command, command.utime), std::nullopt);
  // The same bytes again are a replay; another key, or one changed argument, a bad tag.
  EXPECT_EQ(verifier.Verify(command, command.utime), RejectCause::kReplayed);
  CommandVerifier other({.key = std::string(kClientKey) + "x"});
  EXPECT_EQ(other.Verify(command, command.utime), RejectCause::kBadTag);
  command.args_json = R"({"duration_s": 99})";
  EXPECT_EQ(CommandVerifier({.key = kClientKey}).Verify(command, command.utime), RejectCause::kBadTag);
}

TEST(PythonClient, WithoutAKeyItSendsAnUnsignedCommandThatASecureDaemonRefuses) {
  const std::string hex = PythonCommandHex("");
  ASSERT_EQ(hex.find_first_not_of("0123456789abcdef"), std::string::npos) << "python3 said: " << hex;
  const nanotune_msgs::daemon_command_t command = Decode(hex);
  EXPECT_EQ(command.tag_size, 0);
  EXPECT_EQ(CommandVerifier({.key = kClientKey}).Verify(command, command.utime), RejectCause::kUnsigned);
  EXPECT_EQ(CommandVerifier({}).Verify(command, command.utime), std::nullopt);  // --insecure-commands
}

// What the script's verified_answer() makes of an encoded answer: its state, or "None".
std::string PythonVerdict(const nanotune_msgs::daemon_answer_t& answer, const std::string& nonce,
                          const std::string& key) {
  return RunPython("key = sys.argv[3].encode() or None; "
                   "a = c.verified_answer(bytes.fromhex(sys.argv[1]), sys.argv[2], key); "
                   "print(a.state if a is not None else 'None')",
                   Hex(data::EncodeMessage(answer)) + " '" + nonce + "' '" + key + "'");
}

TEST(PythonClient, ItTakesOnlyTheDaemonsSignedAnswerToItsOwnCommand) {
  nanotune_msgs::daemon_answer_t answer{};
  answer.utime = 1;
  answer.nonce = RandomNonce();
  answer.command = "collect";
  answer.state = "done";
  answer.message = "collected 3 frames";
  answer.payload_json = "{}";
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, kClientKey), "None");  // unsigned
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, ""), "done");    // unsigned, to an --insecure client
  SignAnswer(answer, kClientKey);
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, kClientKey), "done");
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, ""), "None");
  EXPECT_EQ(PythonVerdict(answer, RandomNonce(), kClientKey), "None");  // another command's
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, std::string(kClientKey) + "x"), "None");
  answer.state = "rejected";  // changed after signing
  EXPECT_EQ(PythonVerdict(answer, answer.nonce, kClientKey), "None");
}

}  // namespace
}  // namespace nanotune::services
