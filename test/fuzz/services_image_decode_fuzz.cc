// libFuzzer entry point: the daemon's checked decoder of nanotune_msgs::image_t
// (services/message_intake.h) and its content validation, on arbitrary bytes.
#include <cstddef>
#include <cstdint>
#include <string>

#include "services/message_intake.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace nanotune::services;
  RejectCause cause;
  auto message = DecodeChecked<nanotune_msgs::image_t>(data, static_cast<int>(size), &cause);
  if (!message) return 0;
  std::string detail;
  if (!ValidateFrame(*message, &detail)) {
    const cv::Mat frame = nanotune::data::FrameImage(*message);  // reads stride * 96 bytes: must stay in bounds
    (void)frame;
  }
  return 0;
}
