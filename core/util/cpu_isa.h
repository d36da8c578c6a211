#pragma once
// Which SIMD level the kernels run at, chosen once per process from what the CPU has:
// one binary for every x86-64 ground laptop. NANOTUNE_ISA=avx512|avx2|portable forces
// a level (lower than or equal to the CPU's only), so every level is tested and
// benchmarked on one machine. Integer kernels give the same bits at every level; float
// kernels agree within the float tests' error bounds.

#include <string_view>

namespace nanotune {

enum class Isa {
  kPortable,  // baseline x86-64 (SSE2), or any other CPU
  kAvx2,      // AVX2 + FMA + BMI2 (x86-64-v3)
  kAvx512,    // AVX-512 F/BW/DQ/VL + VNNI
};

// The best level this CPU supports (cpuid and the OS's saved register state).
Isa DetectedIsa();

// The level in use: DetectedIsa(), or NANOTUNE_ISA when set. Decided on the first call
// and fixed for the life of the process. Throws std::runtime_error naming the value when
// NANOTUNE_ISA is not one of the names, or asks for more than the CPU has.
Isa ActiveIsa();

std::string_view IsaName(Isa isa);  // "avx512", "avx2", "portable"

}  // namespace nanotune
