// libFuzzer entry point: the checked decoder of nanotune_msgs::daemon_status_t
// (services/message_intake.h; clients such as `nanotune command` decode it), on
// arbitrary bytes: a decoded message must re-encode to the same bytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#include "services/message_intake.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace nanotune::services;
  RejectCause cause;
  auto message = DecodeChecked<nanotune_msgs::daemon_status_t>(data, static_cast<int>(size), &cause);
  if (!message) return 0;
  const std::vector<uint8_t> again = nanotune::data::EncodeMessage(*message);
  if (again.size() != size || std::memcmp(again.data(), data, size) != 0) std::abort();
  return 0;
}
