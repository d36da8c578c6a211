#pragma once
// The per-level copies of the integer kernels (core/util/cpu_isa.h): kernels.h's entry
// points pick one of these from ActiveIsa(), and tests call each directly against the
// baseline loops. Each level's unit is compiled with its own target flags
// (quant/CMakeLists.txt) and defines nothing but the functions below, so no baseline
// caller can be linked to code it cannot run. Call a level's function only when
// ActiveIsa() is at least that level. Integer sums are exact: every level gives the
// bits the baseline loops give.

#include <cstdint>

#include "quant/int/int_model.h"
#include "quant/int/kernels.h"

namespace nanotune::quant {

// AVX2 + FMA + BMI2 (x86-64-v3): the baseline loops, vectorised for 256-bit registers.
void Im2ColAvx2(const Stage& stage, const uint8_t* x, uint8_t* col);
void ForwardAccumulateAvx2(const Stage& stage, const uint8_t* x, uint8_t* col, int32_t* acc);
void InputGradientGroupAvx2(const Stage& stage, const int16_t* d, int count, int32_t* dcol, int64_t* dx,
                            const uint8_t* mask, uint64_t* masked_max);
void WeightGradientRowsAvx2(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g);
void RequantizeConvAvx2(const Stage& stage, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass);
void MaxPoolForwardAvx2(const Stage& stage, const uint8_t* x, uint8_t* y, uint8_t* argmax);
uint64_t MaskedMaxAbsAvx2(const int64_t* error, const uint8_t* y, int64_t length);
ErrorRowSums RoundErrorRowAvx2(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16);
void ScaleErrorRowAvx2(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16);
void MaxPoolUnpoolAvx2(const Stage& stage, const int16_t* dy, const uint8_t* argmax, int16_t* dx);
void SquareRootsAvx2(const uint64_t* v, int64_t n, uint64_t* root);
void AdamMomentsAvx2(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                     int64_t* v, uint64_t* root_input);

// AVX-512 F/BW/VL + VNNI: the same for 512-bit registers, and the conv forward with
// vpdpbusd (uint8 activations x int8 weights, 4 products per int32 lane).
void Im2ColAvx512(const Stage& stage, const uint8_t* x, uint8_t* col);
void ForwardAccumulateAvx512(const Stage& stage, const uint8_t* x, uint8_t* col, int32_t* acc);
// Convs of stride 1 or 2 as a direct transposed conv; other stages through rows of
// W^T d. `scratch` of InputGradientScratchAvx512(stage, count) int32.
int64_t InputGradientScratchAvx512(const Stage& stage, int count);
void InputGradientGroupAvx512(const Stage& stage, const int16_t* d, int count, int32_t* scratch, int64_t* dx,
                              const uint8_t* mask, uint64_t* masked_max);
void WeightGradientRowsAvx512(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g);
void RequantizeConvAvx512(const Stage& stage, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass);
void MaxPoolForwardAvx512(const Stage& stage, const uint8_t* x, uint8_t* y, uint8_t* argmax);
uint64_t MaskedMaxAbsAvx512(const int64_t* error, const uint8_t* y, int64_t length);
ErrorRowSums RoundErrorRowAvx512(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16);
void ScaleErrorRowAvx512(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16);
void MaxPoolUnpoolAvx512(const Stage& stage, const int16_t* dy, const uint8_t* argmax, int16_t* dx);
void SquareRootsAvx512(const uint64_t* v, int64_t n, uint64_t* root);
void AdamMomentsAvx512(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                       int64_t* v, uint64_t* root_input);
// The scratch bytes of the two below for one sample of `stage` (VnniScratchBytes).
int64_t VnniScratchBytesAvx512(const Stage& stage);
// acc [out_c][out_pixels] for a conv stage; `scratch` of VnniScratchBytes bytes
// (kernels.h).
void ForwardAccumulateVnni(const Stage& stage, const uint8_t* x, uint8_t* scratch, int32_t* acc);
// ForwardAccumulateVnni and RequantizeConvAvx512 fused: y [out_c][out_pixels] uint8
// (and relu_pass, when not null); convs with in_c a multiple of 4 and stride 1 or 2
// directly, without im2col.
void ForwardConvVnni(const Stage& stage, const uint8_t* x, int in_exp, uint8_t* scratch, uint8_t* y,
                     uint8_t* relu_pass);

}  // namespace nanotune::quant
