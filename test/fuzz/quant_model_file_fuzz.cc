// Fuzzes quant::ParseIntModel, the integer model file (.ntq) loader: any bytes must give
// a model or a std::exception naming the file and the field, never a crash, a leak or
// undefined behaviour. The CRC-32 trailer is recomputed over the input first, so that
// mutations reach the field checks behind the checksum instead of all failing on it.
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>

#include <zlib.h>

#include "quant/int_model_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  if (bytes.size() >= 8) {
    const uint32_t crc = static_cast<uint32_t>(
        crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()), static_cast<uInt>(bytes.size() - 4)));
    for (int i = 0; i < 4; ++i) bytes[bytes.size() - 4 + i] = static_cast<char>((crc >> (8 * i)) & 0xFF);
  }
  try {
    const nanotune::quant::IntModel model = nanotune::quant::ParseIntModel(bytes, "fuzz.ntq");
    // What loads must serialise back to the very bytes it came from.
    if (nanotune::quant::SerializeIntModel(model) != bytes) __builtin_trap();
  } catch (const std::exception&) {
    // A clear error is the expected outcome for most inputs.
  }
  return 0;
}
