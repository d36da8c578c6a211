// One call into each top module, so that their link interfaces (OpenSSL, zlib, ...)
// must resolve from the installed package alone. Prints SHA-256("abc") through
// services (FIPS 180-2's test vector), then whether quant refuses an empty model file.
#include <cstdio>
#include <stdexcept>

#include "gapmodel/step_cost.h"
#include "quant/int_model_file.h"
#include "services/command_auth.h"

int main() {
  std::printf("%s\n", nanotune::services::Sha256Hex("abc", 3).c_str());
  try {
    nanotune::quant::ParseIntModel("", "empty.ntq");
    std::printf("accepted\n");
  } catch (const std::runtime_error&) {
    std::printf("refused\n");
  }
  return 0;
}
