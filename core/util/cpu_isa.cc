#include "core/util/cpu_isa.h"

#include <cstdlib>
#include <stdexcept>
#include <string>

namespace nanotune {
namespace {

Isa ParseIsa(std::string_view name) {
  if (name == "avx512") return Isa::kAvx512;
  if (name == "avx2") return Isa::kAvx2;
  if (name == "portable") return Isa::kPortable;
  throw std::runtime_error("NANOTUNE_ISA='" + std::string(name) +
                           "' is not a level: use avx512, avx2 or portable");
}

Isa ChooseActiveIsa() {
  const Isa detected = DetectedIsa();
  const char* forced = std::getenv("NANOTUNE_ISA");
  if (forced == nullptr || *forced == '\0') return detected;
  const Isa wanted = ParseIsa(forced);
  if (static_cast<int>(wanted) > static_cast<int>(detected)) {
    throw std::runtime_error("NANOTUNE_ISA=" + std::string(forced) + " asks for more than this CPU has (" +
                             std::string(IsaName(detected)) + ")");
  }
  return wanted;
}

}  // namespace

Isa DetectedIsa() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  const bool avx512 = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                      __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
                      __builtin_cpu_supports("avx512vnni") && __builtin_cpu_supports("bmi2");
  if (avx512) return Isa::kAvx512;
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                    __builtin_cpu_supports("bmi2");
  if (avx2) return Isa::kAvx2;
#endif
  return Isa::kPortable;
}

Isa ActiveIsa() {
  static const Isa active = ChooseActiveIsa();
  return active;
}

std::string_view IsaName(Isa isa) {
  switch (isa) {
    case Isa::kAvx512: return "avx512";
    case Isa::kAvx2: return "avx2";
    case Isa::kPortable: return "portable";
  }
  return "portable";
}

}  // namespace nanotune
