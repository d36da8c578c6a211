// libFuzzer entry point: the AI-deck bridge's CPX stream parser, image assembler and
// frame conversion (services/cpx.h) on an arbitrary TCP byte stream, fed in two
// pieces split at the first byte's value to exercise packets across reads.
#include <cstddef>
#include <cstdint>
#include <string>

#include "services/cpx.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace nanotune::services;
  CpxStreamParser parser;
  CpxImageAssembler assembler;
  const size_t split = size == 0 ? 0 : data[0] % (size + 1);
  for (auto [begin, end] : {std::pair<size_t, size_t>{0, split}, {split, size}}) {
    parser.Feed(data + begin, end - begin);
    while (auto packet = parser.Next()) {
      if (auto image = assembler.Feed(*packet)) {
        std::string why;
        (void)FrontnetFrameFromCpx(*image, &why);
      }
    }
  }
  return 0;
}
