// libFuzzer entry point: the command path of the daemon on arbitrary bytes -- the
// checked daemon_command_t decoder, then HMAC verification with a key and the
// insecure verifier (time window, nonce memory). A forged input must never verify
// under the key (the fuzzer cannot know it).
#include <cstddef>
#include <cstdint>
#include <cstdlib>

#include "services/command_auth.h"
#include "services/message_intake.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace nanotune::services;
  RejectCause cause;
  auto command = DecodeChecked<nanotune_msgs::daemon_command_t>(data, static_cast<int>(size), &cause);
  if (!command) return 0;
  static CommandVerifier keyed({.key = std::string("fuzzing key that is not in any input"), .window_us = 30'000'000});
  static CommandVerifier insecure({.key = std::nullopt, .window_us = 30'000'000});
  const int64_t now = command->utime;  // inside the window, so the nonce logic runs
  if (!keyed.Verify(*command, now).has_value()) std::abort();  // forged yet accepted
  (void)insecure.Verify(*command, now);
  return 0;
}
