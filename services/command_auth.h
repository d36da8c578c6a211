#pragma once
// Command authentication: HMAC-SHA256 (OpenSSL) over the whole command, a nonce and
// the send time. The tag is computed over the command's own LCM encoding with an
// empty tag (tag_size = 0), so every field -- fingerprint, send time, nonce, name
// and arguments -- is covered and any client that can encode the message can sign
// it (services/python/nanotune_client.py does it in a few lines).
//
// A verifier rejects a command whose tag does not verify, whose send time is more
// than `window` away from its own clock, or whose nonce it has seen (nonces are kept
// for as long as their command could still be inside the window, so memory is
// bounded by the command rate times the window).

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "nanotune_msgs/daemon_command_t.hpp"
#include "services/message_intake.h"

namespace nanotune::services {

// The shared secret of a key file: its bytes with trailing whitespace removed.
// Throws std::runtime_error naming the file when it cannot be read, is group- or
// world-accessible (mode & 077 != 0: "chmod 600 FILE"), belongs to another user, or
// holds fewer than 16 bytes.
std::string LoadCommandKey(const std::string& path);

// HMAC-SHA256 of `bytes` under `key` (32 bytes).
std::vector<uint8_t> HmacSha256(const std::string& key, const std::vector<uint8_t>& bytes);
// SHA-256 of `bytes` as 64 lower-case hex digits.
std::string Sha256Hex(const void* bytes, size_t size);

// Sets command.tag to the HMAC of the command encoded with an empty tag.
void SignCommand(nanotune_msgs::daemon_command_t& command, const std::string& key);
// 16 random bytes (OpenSSL RAND_bytes) as hex: a nonce.
std::string RandomNonce();

struct VerifierOptions {
  std::optional<std::string> key;  // none: commands accepted unsigned (--insecure-commands)
  int64_t window_us = 30'000'000;   // |send time - now| allowed
};

class CommandVerifier {
 public:
  explicit CommandVerifier(VerifierOptions options) : options_(std::move(options)) {}
  // nullopt when the command may run; its nonce is remembered then.
  std::optional<RejectCause> Verify(const nanotune_msgs::daemon_command_t& command, int64_t now_us);
  bool insecure() const { return !options_.key.has_value(); }

 private:
  VerifierOptions options_;
  std::mutex mutex_;
  std::map<std::string, int64_t> seen_;  // nonce -> send time
};

}  // namespace nanotune::services
