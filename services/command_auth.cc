#include "services/command_auth.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include "core/util/atomic_file.h"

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

// The encoding a tag covers: the message with an empty tag.
template <typename Message>
std::vector<uint8_t> UnsignedEncoding(const Message& message) {
  Message copy = message;
  copy.tag_size = 0;
  copy.tag.clear();
  return data::EncodeMessage(copy);
}

// Closes a descriptor on every way out of LoadCommandKey.
struct FileDescriptor {
  int fd;
  ~FileDescriptor() {
    if (fd >= 0) close(fd);
  }
};

}  // namespace

std::string LoadCommandKey(const std::string& path) {
  const FileDescriptor file{open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOCTTY | O_NONBLOCK)};
  if (file.fd < 0) throw std::runtime_error("key file " + path + " cannot be opened: " + std::strerror(errno));
  struct stat info {};
  if (fstat(file.fd, &info) != 0) throw std::runtime_error("key file " + path + " cannot be read");
  if (!S_ISREG(info.st_mode)) throw std::runtime_error("key file " + path + " is not a regular file");
  if ((info.st_mode & 077) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%03o", static_cast<unsigned>(info.st_mode & 0777));
    throw std::runtime_error("key file " + path + " has mode " + mode +
                             ": it must be readable by its owner only (chmod 600 " + path + ")");
  }
  if (info.st_uid != geteuid()) throw std::runtime_error("key file " + path + " belongs to another user");
  constexpr off_t kMaxKeyBytes = 1 << 16;  // a key, not a data file
  if (info.st_size > kMaxKeyBytes) {
    throw std::runtime_error("key file " + path + " holds " + std::to_string(info.st_size) +
                             " bytes; a key is at most 65536");
  }
  std::string key;
  char buffer[4096];
  for (;;) {
    const ssize_t n = read(file.fd, buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw std::runtime_error("key file " + path + " cannot be read: " + std::strerror(errno));
    if (n == 0) break;
    key.append(buffer, static_cast<size_t>(n));
    if (key.size() > static_cast<size_t>(kMaxKeyBytes)) throw std::runtime_error("key file " + path + " grew while read");
  }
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

std::string Hex(const uint8_t* bytes, size_t size) {
  static const char* digits = "0123456789abcdef";
  std::string out(2 * size, '0');
  for (size_t k = 0; k < size; ++k) {
    out[2 * k] = digits[bytes[k] >> 4];
    out[2 * k + 1] = digits[bytes[k] & 15];
  }
  return out;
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

void SignAnswer(nanotune_msgs::daemon_answer_t& answer, const std::string& key) {
  answer.tag = HmacSha256(key, UnsignedEncoding(answer));
  answer.tag_size = static_cast<int32_t>(answer.tag.size());
}

namespace {

template <typename Message>
bool TagVerifies(const Message& message, const std::string& key) {
  const std::vector<uint8_t> expected = HmacSha256(key, UnsignedEncoding(message));
  return message.tag.size() == expected.size() &&
         CRYPTO_memcmp(message.tag.data(), expected.data(), expected.size()) == 0;
}

}  // namespace

bool AnswerVerifies(const nanotune_msgs::daemon_answer_t& answer, const std::optional<std::string>& key) {
  if (!key) return answer.tag_size == 0;
  return answer.tag_size != 0 && TagVerifies(answer, *key);
}

std::string RandomNonce() {
  uint8_t bytes[16];
  if (RAND_bytes(bytes, sizeof bytes) != 1) throw std::runtime_error("OpenSSL RAND_bytes failed");
  return Hex(bytes, sizeof bytes);
}

bool LcmUrlReachesBeyondHost(const std::string& url) {
  const size_t scheme_end = url.find("://");
  // "" is whatever LCM_DEFAULT_URL says: not known to stay here.
  if (scheme_end == std::string::npos) return true;
  const std::string provider = url.substr(0, scheme_end);
  const std::string rest = url.substr(scheme_end + 3);
  if (provider == "memq" || provider == "file") return false;
  const size_t query = rest.find('?');
  const std::string address = rest.substr(0, query);
  if (provider == "tcpq") {
    std::string host = address.substr(0, address.rfind(':'));
    if (address.find(':') == std::string::npos) host = address;
    return !(host.empty() || host == "localhost" || host == "[::1]" || host == "::1" || host.rfind("127.", 0) == 0);
  }
  if (provider == "udpm") {
    // LCM's udpm default ttl is 0: the packets stay on this host.
    if (query == std::string::npos) return false;
    std::stringstream options(rest.substr(query + 1));
    std::string option;
    while (std::getline(options, option, '&')) {
      if (option.rfind("ttl=", 0) == 0) return option != "ttl=0";
    }
    return false;
  }
  return true;
}

CommandVerifier::CommandVerifier(VerifierOptions options, int64_t now_us) : options_(std::move(options)) {
  if (options_.max_nonces < 1) options_.max_nonces = 1;
  if (options_.state_path.empty()) return;
  std::ifstream in(options_.state_path);
  if (!in) return;  // the first start
  try {
    const nlohmann::json state = nlohmann::json::parse(in);
    floor_utime_ = state.at("floor_utime").get<int64_t>();
    for (const auto& [nonce, utime] : state.at("nonces").items()) {
      seen_[nonce] = utime.get<int64_t>();
      by_time_.emplace(utime.get<int64_t>(), nonce);
    }
  } catch (const std::exception& e) {
    std::cerr << "daemon: " << options_.state_path << " cannot be read (" << e.what()
              << "); refusing every command sent before now\n";
    seen_.clear();
    by_time_.clear();
    floor_utime_ = now_us;
  }
}

size_t CommandVerifier::remembered() const {
  std::lock_guard lock(mutex_);
  return seen_.size();
}

int64_t CommandVerifier::floor_utime() const {
  std::lock_guard lock(mutex_);
  return floor_utime_;
}

void CommandVerifier::ForgetLocked(std::map<std::string, int64_t>::iterator it) {
  floor_utime_ = std::max(floor_utime_, it->second);
  by_time_.erase({it->second, it->first});
  seen_.erase(it);
}

void CommandVerifier::SaveLocked() const {
  if (options_.state_path.empty()) return;
  nlohmann::json nonces = nlohmann::json::object();
  for (const auto& [nonce, utime] : seen_) nonces[nonce] = utime;
  const nlohmann::json state = {{"floor_utime", floor_utime_}, {"nonces", nonces}};
  WriteFileAtomically(options_.state_path, state.dump(), Overwrite::kYes);
}

std::optional<RejectCause> CommandVerifier::Verify(const nanotune_msgs::daemon_command_t& command, int64_t now_us) {
  if (options_.key) {
    if (command.tag_size == 0) return RejectCause::kUnsigned;
    if (!TagVerifies(command, *options_.key)) return RejectCause::kBadTag;
  }
  // Only an authentic command gets this far, so only authentic nonces take memory.
  const int64_t age = SaturatedDifference(now_us, command.utime);
  if (age > options_.window_us || age < -options_.window_us) return RejectCause::kStale;
  if (command.nonce.empty() || command.nonce.size() > 128) return RejectCause::kBadCommand;
  std::lock_guard lock(mutex_);
  if (seen_.count(command.nonce) != 0) return RejectCause::kReplayed;
  // At or before a nonce already let go: it may have been that one.
  if (command.utime <= floor_utime_) return RejectCause::kStale;
  while (!by_time_.empty() && SaturatedDifference(now_us, by_time_.begin()->first) > 2 * options_.window_us) {
    ForgetLocked(seen_.find(by_time_.begin()->second));
  }
  while (seen_.size() >= options_.max_nonces) ForgetLocked(seen_.find(by_time_.begin()->second));
  seen_.emplace(command.nonce, command.utime);
  by_time_.emplace(command.utime, command.nonce);
  SaveLocked();  // before the command runs: a restart must refuse its replay
  return std::nullopt;
}

}  // namespace nanotune::services
