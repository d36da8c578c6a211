// kernels_loops.h compiled for AVX2 (quant/CMakeLists.txt sets the flags).
#include "quant/int/internal/kernels_isa.h"
#include "quant/int/internal/kernels_loops.h"

namespace nanotune::quant {

void Im2ColAvx2(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColLoops(s, x, col); }

void ForwardAccumulateAvx2(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  ForwardAccumulateLoops(s, x, col, acc);
}

void InputGradientGroupAvx2(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx,
                            const uint8_t* mask, uint64_t* masked_max) {
  InputGradientGroupLoops(s, d, count, dcol, dx);
  if (masked_max != nullptr) *masked_max = MaskedMaxAbsLoops(dx, mask, count * s.in_count());
}

void WeightGradientRowsAvx2(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g) {
  WeightGradientRowsLoops(d, col, out_c, taps, length, g);
}

void RequantizeConvAvx2(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass) {
  RequantizeConvLoops(s, acc, in_exp, y, relu_pass);
}

void MaxPoolForwardAvx2(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  MaxPoolForwardLoops(s, x, y, argmax);
}

uint64_t MaskedMaxAbsAvx2(const int64_t* error, const uint8_t* y, int64_t length) {
  return MaskedMaxAbsLoops(error, y, length);
}

ErrorRowSums RoundErrorRowAvx2(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16) {
  return RoundErrorRowLoops(error, y, length, shift, e16);
}

void ScaleErrorRowAvx2(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  ScaleErrorRowLoops(e16, m, shift, length, d16);
}

void MaxPoolUnpoolAvx2(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  MaxPoolUnpoolLoops(s, dy, argmax, dx);
}

void SquareRootsAvx2(const uint64_t* v, int64_t n, uint64_t* root) { SquareRootsLoops(v, n, root); }

}  // namespace nanotune::quant
