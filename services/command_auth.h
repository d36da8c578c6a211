#pragma once
// Command authentication: HMAC-SHA256 (OpenSSL) over the whole command, a nonce and
// the send time. The tag is computed over the command's own LCM encoding with an
// empty tag (tag_size = 0), so every field -- fingerprint, send time, nonce, name
// and arguments -- is covered and any client that can encode the message can sign
// it (services/python/nanotune_client.py does it in a few lines). The daemon's
// answers (daemon_answer_t) are signed the same way under the same key, so a client
// can tell the daemon's answer to its own command from anything else on the bus.
//
// A verifier rejects a command whose tag does not verify, whose send time is more
// than `window` away from its own clock, or whose nonce it has seen. Nonces are kept
// while their command could still be inside the window, at most `max_nonces` of
// them; a nonce that is let go raises a floor, and a command sent at or before the
// floor is refused, so forgetting never lets a replay in. With a `state_path` the
// remembered nonces and the floor are written there (atomically) before a command is
// let through, and read back on start: a restarted daemon refuses what it took before.

#include <cstdint>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "nanotune_msgs/daemon_answer_t.hpp"
#include "nanotune_msgs/daemon_command_t.hpp"
#include "services/message_intake.h"

namespace nanotune::services {

// The shared secret of a key file: its bytes with trailing whitespace removed. The
// file is opened once and checked on that descriptor (fstat), so what is checked is
// what is read. Throws std::runtime_error naming the file when it cannot be read, is
// not a regular file, is group- or world-accessible (mode & 077 != 0: "chmod 600
// FILE"), belongs to another user, or holds fewer than 16 bytes.
std::string LoadCommandKey(const std::string& path);

// HMAC-SHA256 of `bytes` under `key` (32 bytes).
std::vector<uint8_t> HmacSha256(const std::string& key, const std::vector<uint8_t>& bytes);
// `size` bytes as 2 * size lower-case hex digits.
std::string Hex(const uint8_t* bytes, size_t size);
inline std::string Hex(const std::vector<uint8_t>& bytes) { return Hex(bytes.data(), bytes.size()); }
// SHA-256 of `bytes` as 64 lower-case hex digits.
std::string Sha256Hex(const void* bytes, size_t size);

// Sets command.tag to the HMAC of the command encoded with an empty tag.
void SignCommand(nanotune_msgs::daemon_command_t& command, const std::string& key);
// The same for an answer.
void SignAnswer(nanotune_msgs::daemon_answer_t& answer, const std::string& key);
// True when `answer` carries a tag that verifies under `key` (constant-time compare);
// with no key (an --insecure client), true only for an unsigned answer.
bool AnswerVerifies(const nanotune_msgs::daemon_answer_t& answer, const std::optional<std::string>& key);
// 16 random bytes (OpenSSL RAND_bytes) as hex: a nonce.
std::string RandomNonce();

// True when an LCM URL can carry messages beyond this host: udpm:// with a ttl above
// 0, tcpq:// to an address that is not loopback, or a provider this function does
// not know, or "" (LCM_DEFAULT_URL's choice). memq://, file:// and loopback tcpq://
// stay here; udpm:// defaults to ttl 0. `--insecure-commands` refuses such a URL unless told otherwise.
bool LcmUrlReachesBeyondHost(const std::string& url);

struct VerifierOptions {
  std::optional<std::string> key;  // none: commands accepted unsigned (--insecure-commands)
  int64_t window_us = 30'000'000;  // |send time - now| allowed
  std::string state_path = "";     // where nonces survive restarts ("": memory only)
  size_t max_nonces = 1024;        // nonces remembered at most
};

class CommandVerifier {
 public:
  // Reads state_path when it exists. A file that cannot be read or parsed is reported
  // (stderr) and replaced by a floor at `now_us`: commands sent before this start are
  // refused then, since which of them ran cannot be known.
  explicit CommandVerifier(VerifierOptions options, int64_t now_us = 0);
  // nullopt when the command may run; its nonce is remembered (and written to
  // state_path) then. Throws std::runtime_error when the state file cannot be written
  // (the command must not run: a restart could not refuse its replay).
  std::optional<RejectCause> Verify(const nanotune_msgs::daemon_command_t& command, int64_t now_us);
  bool insecure() const { return !options_.key.has_value(); }
  const std::optional<std::string>& key() const { return options_.key; }
  size_t remembered() const;
  int64_t floor_utime() const;

 private:
  void ForgetLocked(std::map<std::string, int64_t>::iterator it);
  void SaveLocked() const;

  VerifierOptions options_;
  mutable std::mutex mutex_;
  std::map<std::string, int64_t> seen_;        // nonce -> send time
  std::set<std::pair<int64_t, std::string>> by_time_;  // (send time, nonce), oldest first
  int64_t floor_utime_ = std::numeric_limits<int64_t>::min();  // refused at or before
};

}  // namespace nanotune::services
