// The AVX2 and AVX-512 level entry points (kernels_isa.h) for a build on another CPU
// (RISC-V, the rv64 proxy for GAP8: scripts/riscv_check.sh): there DetectedIsa() is
// always the baseline and NANOTUNE_ISA cannot ask for more, so kernels.cc never calls
// them; they exist so that its dispatch links, and abort. Not compiled on x86, where
// quant/CMakeLists.txt builds kernels_avx2.cc and kernels_avx512.cc (x86 intrinsics).
#if defined(__x86_64__) || defined(__i386__)
#error "kernels_levels_other_cpu.cc is for CPUs without the x86 level units"
#endif

#include <cstdlib>

#include "quant/int/internal/kernels_isa.h"

namespace nanotune::quant {
namespace {

[[noreturn]] void Unreachable() { std::abort(); }  // ActiveIsa() is kPortable on this CPU

}  // namespace

void Im2ColAvx2(const Stage&, const uint8_t*, uint8_t*) { Unreachable(); }
void ForwardAccumulateAvx2(const Stage&, const uint8_t*, uint8_t*, int32_t*) { Unreachable(); }
void InputGradientGroupAvx2(const Stage&, const int16_t*, int, int32_t*, int64_t*, const uint8_t*, uint64_t*) {
  Unreachable();
}
void WeightGradientRowsAvx2(const int16_t*, const uint8_t*, int, int, int64_t, int64_t*) { Unreachable(); }
void RequantizeConvAvx2(const Stage&, const int32_t*, int, uint8_t*, uint8_t*) { Unreachable(); }
void MaxPoolForwardAvx2(const Stage&, const uint8_t*, uint8_t*, uint8_t*) { Unreachable(); }
uint64_t MaskedMaxAbsAvx2(const int64_t*, const uint8_t*, int64_t) { Unreachable(); }
ErrorRowSums RoundErrorRowAvx2(const int64_t*, const uint8_t*, int64_t, int, int16_t*) { Unreachable(); }
void ScaleErrorRowAvx2(const int16_t*, int64_t, int, int64_t, int16_t*) { Unreachable(); }
void MaxPoolUnpoolAvx2(const Stage&, const int16_t*, const uint8_t*, int16_t*) { Unreachable(); }
void SquareRootsAvx2(const uint64_t*, int64_t, uint64_t*) { Unreachable(); }
void AdamMomentsAvx2(const int64_t*, int64_t, int, int64_t, int64_t, int, int64_t*, int64_t*, uint64_t*) {
  Unreachable();
}

void Im2ColAvx512(const Stage&, const uint8_t*, uint8_t*) { Unreachable(); }
void ForwardAccumulateAvx512(const Stage&, const uint8_t*, uint8_t*, int32_t*) { Unreachable(); }
int64_t InputGradientScratchAvx512(const Stage&, int) { Unreachable(); }
void InputGradientGroupAvx512(const Stage&, const int16_t*, int, int32_t*, int64_t*, const uint8_t*, uint64_t*) {
  Unreachable();
}
void WeightGradientRowsAvx512(const int16_t*, const uint8_t*, int, int, int64_t, int64_t*) { Unreachable(); }
void RequantizeConvAvx512(const Stage&, const int32_t*, int, uint8_t*, uint8_t*) { Unreachable(); }
void MaxPoolForwardAvx512(const Stage&, const uint8_t*, uint8_t*, uint8_t*) { Unreachable(); }
uint64_t MaskedMaxAbsAvx512(const int64_t*, const uint8_t*, int64_t) { Unreachable(); }
ErrorRowSums RoundErrorRowAvx512(const int64_t*, const uint8_t*, int64_t, int, int16_t*) { Unreachable(); }
void ScaleErrorRowAvx512(const int16_t*, int64_t, int, int64_t, int16_t*) { Unreachable(); }
void MaxPoolUnpoolAvx512(const Stage&, const int16_t*, const uint8_t*, int16_t*) { Unreachable(); }
void SquareRootsAvx512(const uint64_t*, int64_t, uint64_t*) { Unreachable(); }
void AdamMomentsAvx512(const int64_t*, int64_t, int, int64_t, int64_t, int, int64_t*, int64_t*, uint64_t*) {
  Unreachable();
}
int64_t VnniScratchBytesAvx512(const Stage&) { Unreachable(); }
void ForwardAccumulateVnni(const Stage&, const uint8_t*, uint8_t*, int32_t*) { Unreachable(); }
void ForwardConvVnni(const Stage&, const uint8_t*, int, uint8_t*, uint8_t*, uint8_t*) { Unreachable(); }

}  // namespace nanotune::quant
