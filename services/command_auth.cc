#include <limits>
#include "services/command_auth.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

namespace nanotune::services {
namespace {

// a - b, clamped to the int64 range: send times come off the wire and may be anything.
int64_t SaturatedDifference(int64_t a, int64_t b) {
  int64_t difference;
  if (__builtin_sub_overflow(a, b, &difference)) {
    return b < 0 ? std::numeric_limits<int64_t>::max() : std::numeric_limits<int64_t>::min();
  }
  return difference;
}

std::string Hex(const uint8_t* bytes, size_t size) {
  static const char* digits = "0123456789abcdef";
  std::string out(2 * size, '0');
  for (size_t k = 0; k < size; ++k) {
    out[2 * k] = digits[bytes[k] >> 4];
    out[2 * k + 1] = digits[bytes[k] & 15];
  }
  return out;
}

std::vector<uint8_t> UnsignedEncoding(const nanotune_msgs::daemon_command_t& command) {
  nanotune_msgs::daemon_command_t unsigned_command = command;
  unsigned_command.tag_size = 0;
  unsigned_command.tag.clear();
  return data::EncodeMessage(unsigned_command);
}

}  // namespace

std::string LoadCommandKey(const std::string& path) {
  struct stat info {};
  if (stat(path.c_str(), &info) != 0) throw std::runtime_error("key file " + path + " cannot be read");
  if ((info.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%03o", static_cast<unsigned>(info.st_mode & 0777));
    throw std::runtime_error("key file " + path + " has mode " + mode +
                             ": it must be readable by its owner only (chmod 600 " + path + ")");
  }
  if (info.st_uid != geteuid()) throw std::runtime_error("key file " + path + " belongs to another user");
  std::ifstream in(path, std::ios::binary);
  std::stringstream buffer;
  buffer << in.rdbuf();
  if (!in) throw std::runtime_error("key file " + path + " cannot be read");
  std::string key = buffer.str();
  while (!key.empty() && (key.back() == '\n' || key.back() == '\r' || key.back() == ' ' || key.back() == '\t')) {
    key.pop_back();
  }
  if (key.size() < 16) {
    throw std::runtime_error("key file " + path + " holds " + std::to_string(key.size()) +
                             " bytes; use at least 16 (e.g. openssl rand -hex 32 > " + path + ")");
  }
  return key;
}

std::vector<uint8_t> HmacSha256(const std::string& key, const std::vector<uint8_t>& bytes) {
  std::vector<uint8_t> tag(EVP_MAX_MD_SIZE);
  unsigned int length = 0;
  if (HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), bytes.data(), bytes.size(), tag.data(),
           &length) == nullptr) {
    throw std::runtime_error("OpenSSL HMAC-SHA256 failed");
  }
  tag.resize(length);
  return tag;
}

std::string Sha256Hex(const void* bytes, size_t size) {
  uint8_t digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  if (EVP_Digest(bytes, size, digest, &length, EVP_sha256(), nullptr) != 1) {
    throw std::runtime_error("OpenSSL SHA-256 failed");
  }
  return Hex(digest, length);
}

void SignCommand(nanotune_msgs::daemon_command_t& command, const std::string& key) {
  command.tag = HmacSha256(key, UnsignedEncoding(command));
  command.tag_size = static_cast<int32_t>(command.tag.size());
}

std::string RandomNonce() {
  uint8_t bytes[16];
  if (RAND_bytes(bytes, sizeof bytes) != 1) throw std::runtime_error("OpenSSL RAND_bytes failed");
  return Hex(bytes, sizeof bytes);
}

std::optional<RejectCause> CommandVerifier::Verify(const nanotune_msgs::daemon_command_t& command, int64_t now_us) {
  if (options_.key) {
    if (command.tag_size == 0) return RejectCause::kUnsigned;
    const std::vector<uint8_t> expected = HmacSha256(*options_.key, UnsignedEncoding(command));
    if (command.tag.size() != expected.size() ||
        CRYPTO_memcmp(command.tag.data(), expected.data(), expected.size()) != 0) {
      return RejectCause::kBadTag;
    }
  }
  // Only an authentic command gets this far, so only authentic nonces take memory.
  const int64_t age = SaturatedDifference(now_us, command.utime);
  if (age > options_.window_us || age < -options_.window_us) return RejectCause::kStale;
  if (command.nonce.empty() || command.nonce.size() > 128) return RejectCause::kBadCommand;
  std::lock_guard lock(mutex_);
  for (auto it = seen_.begin(); it != seen_.end();) {
    it = (SaturatedDifference(now_us, it->second) > 2 * options_.window_us) ? seen_.erase(it) : std::next(it);
  }
  if (!seen_.emplace(command.nonce, command.utime).second) return RejectCause::kReplayed;
  return std::nullopt;
}

}  // namespace nanotune::services
