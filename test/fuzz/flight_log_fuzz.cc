// Fuzzes data::ReadFlightLog: cut, flipped or made-up LCM logs must give a flight with
// its issues or a std::exception, never a crash, a huge allocation or undefined
// behaviour.
#include <cstdint>
#include <exception>

#include "core/data/flight_log.h"
#include "test/fuzz/fuzz_file_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const nanotune::fuzz::ScratchFolder folder;
  const std::string path = folder.Write("flight.lcmlog", data, size);
  try {
    const nanotune::data::FlightLogReadResult read = nanotune::data::ReadFlightLog(path);
    for (const auto& sample : read.flight.samples) {
      if (sample.image.empty()) __builtin_trap();  // every kept sample has its frame
    }
  } catch (const std::exception&) {
  }
  return 0;
}
