#include "services/aideck_bridge.h"

#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <iostream>
#include <stdexcept>

namespace nanotune::services {

std::map<std::string, int64_t> AiDeckBridge::discarded() const {
  std::map<std::string, int64_t> all = assembly_discards_;
  for (const auto& [cause, n] : conversion_discards_) all[cause] += n;
  return all;
}

std::string AiDeckBridge::RunOnce(const std::atomic<bool>& stop) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const std::string where = host_ + ":" + std::to_string(port_);
  if (getaddrinfo(host_.c_str(), std::to_string(port_).c_str(), &hints, &found) != 0 || found == nullptr) {
    throw std::runtime_error("bridge: cannot resolve " + where);
  }
  int fd = -1;
  for (addrinfo* a = found; a != nullptr && fd < 0; a = a->ai_next) {
    fd = socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd >= 0 && connect(fd, a->ai_addr, a->ai_addrlen) != 0) {
      close(fd);
      fd = -1;
    }
  }
  freeaddrinfo(found);
  if (fd < 0) throw std::runtime_error("bridge: cannot connect to the AI-deck streamer at " + where);

  CpxStreamParser parser;
  CpxImageAssembler assembler;
  std::string ended = "stopped";
  uint8_t buffer[16384];
  while (!stop) {
    pollfd p{fd, POLLIN, 0};
    const int ready = poll(&p, 1, 100);
    if (ready < 0) {
      ended = "poll failed";
      break;
    }
    if (ready == 0) continue;
    const ssize_t n = recv(fd, buffer, sizeof buffer, 0);
    if (n <= 0) {
      ended = n == 0 ? "closed by the streamer" : "read failed";
      break;
    }
    parser.Feed(buffer, static_cast<size_t>(n));
    while (auto packet = parser.Next()) {
      auto image = assembler.Feed(*packet);
      if (!image) continue;
      std::string why;
      if (auto frame = FrontnetFrameFromCpx(*image, &why)) {
        ++frames_;
        on_frame_(*frame);
      } else {
        if (conversion_discards_[why]++ == 0) std::cerr << "bridge: image discarded: " << why << "\n";
      }
    }
    if (parser.broken()) {
      ended = "CPX stream out of sync (packet length below 2)";
      break;
    }
  }
  close(fd);
  for (const auto& [cause, count] : assembler.discarded()) assembly_discards_[cause] += count;
  return ended;
}

}  // namespace nanotune::services
