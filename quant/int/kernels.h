#pragma once
// The integer kernels: forward accumulation, requantisation, the input and weight
// gradients, the error's norm and rounding, max pooling, dropout and Adam's square
// roots. Each is written plainly once (kernels_loops.h: loops the compiler vectorises
// for each CPU level); the AVX-512 level hand-writes the hot ones (kernels_avx512.cc).
// docs/quant.md defines every step; test/quant/kernels_test.cc checks each level
// against the baseline loops and the textbook definitions.

#include <cstdint>

#include "quant/int/int_model.h"

namespace nanotune::quant {

// The kernels with a copy per CPU level (kernels_isa.h) run the one ActiveIsa() picks;
// the *Portable functions are the baseline loops themselves, the reference the levels
// are tested against.

// col [taps][out_pixels] of one sample's input x [in_c][in_h][in_w] (zero padding).
void Im2Col(const Stage& stage, const uint8_t* x, uint8_t* col);
void Im2ColPortable(const Stage& stage, const uint8_t* x, uint8_t* col);
// Scratch bytes the VNNI conv forward (kernels_isa.h) needs for one sample of `stage`.
int64_t VnniScratchBytes(const Stage& stage);

// acc [out_c][out_pixels] = W col: the int32 accumulators of a conv or linear stage
// (a conv at AVX-512 through the VNNI kernel). `col` is scratch of
// VnniScratchBytes(stage) bytes (unused by a linear stage); the Portable loops need
// only taps * out_pixels of it.
void ForwardAccumulate(const Stage& stage, const uint8_t* x, uint8_t* col, int32_t* acc);
void ForwardAccumulatePortable(const Stage& stage, const uint8_t* x, uint8_t* col, int32_t* acc);

// The requantised output of channel c before saturation, in units of 2^out_exp,
// with the input at exponent `in_exp` (the stage's own, or one more after dropout).
int64_t Requantize(const Stage& stage, int c, int32_t acc, int in_exp);
// Conv: ReLU and saturation to uint8. Linear: saturation to int32 (the Q16 pose).
// With `relu_pass` (the training forward), also relu_pass = max(y, 1 where the value
// before rounding to 2^out_exp, RoundShift(acc m_c, s1) + b_c, is positive): nonzero
// exactly where the ReLU passes the error, which y alone does not tell where a positive
// value rounds to 0; y where y > 0 (docs/quant.md, "Backward").
void RequantizeConv(const Stage& stage, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass = nullptr);
void RequantizeConvPortable(const Stage& stage, const int32_t* acc, int in_exp, uint8_t* y,
                            uint8_t* relu_pass = nullptr);
void RequantizeLinear(const Stage& stage, const int32_t* acc, int in_exp, int32_t* y);
// A conv stage's uint8 output: ForwardAccumulate then RequantizeConv (`acc` their
// int32 scratch), fused at AVX-512 where the accumulators are requantised in registers.
void ForwardConv(const Stage& stage, const uint8_t* x, int in_exp, uint8_t* col, int32_t* acc, uint8_t* y,
                 uint8_t* relu_pass = nullptr);

// dx [in_c][in_h][in_w] = sum over channels and taps of W * d for each of `count`
// samples, d their dL/dacc (int16) side by side per channel ([out_c][count *
// out_pixels]; one sample's [out_c][out_pixels] as it is): rows long enough to
// vectorise where a stage's outputs are small. dx [count][in_count], exact (int64);
// `scratch` of InputGradientScratch(stage, count) int32.
int64_t InputGradientScratch(const Stage& stage, int count);
// With `masked_max`, also *masked_max = MaskedMaxAbs(dx, mask, count * in_count): the
// norm the stage in front takes next, formed where dx is written (mask [count]
// [in_count], the front stage's outputs).
void InputGradientGroup(const Stage& stage, const int16_t* d, int count, int32_t* scratch, int64_t* dx,
                        const uint8_t* mask = nullptr, uint64_t* masked_max = nullptr);
void InputGradientGroupPortable(const Stage& stage, const int16_t* d, int count, int32_t* scratch, int64_t* dx,
                                const uint8_t* mask = nullptr, uint64_t* masked_max = nullptr);

// g [out_c][taps] += sum_j d[oc][j] col[t][j] over rows of `length`: one sample's
// pixels (col as from Im2Col, length = out_pixels), or several samples' side by side.
// Exact.
void AccumulateWeightGradientRows(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length,
                                  int64_t* g);
void AccumulateWeightGradientRowsPortable(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length,
                                          int64_t* g);

// Max pool (no padding): y = window maximum, argmax = kh * kernel + kw of the first
// maximum in row-major window order.
void MaxPoolForward(const Stage& stage, const uint8_t* x, uint8_t* y, uint8_t* argmax);
void MaxPoolForwardPortable(const Stage& stage, const uint8_t* x, uint8_t* y, uint8_t* argmax);
// dx (int64, in_count) = each output's error at its argmax, summed where windows
// overlap; every element of dx is written.
void MaxPoolBackward(const Stage& stage, const int64_t* dy, const uint8_t* argmax, int64_t* dx);
// Whether the pool's windows tile its input: each input in exactly one window.
bool PoolTilesItsInput(const Stage& stage);
// For a pool that tiles its input: dx = each window's dy at its argmax, 0 elsewhere
// (MaxPoolBackward's value, in int16).
void MaxPoolUnpool(const Stage& stage, const int16_t* dy, const uint8_t* argmax, int16_t* dx);
void MaxPoolUnpoolPortable(const Stage& stage, const int16_t* dy, const uint8_t* argmax, int16_t* dx);

// The backward's error at a parameter stage's output, one row (a channel of one
// sample, or a linear stage's outputs) at a time; `y` is the stage's uint8 output, whose
// zeros are where ReLU stops the error (nullptr: a linear stage, nothing stopped).
// MaskedMaxAbs: the largest |error| where it passes (Norm16's shift comes from it).
uint64_t MaskedMaxAbs(const int64_t* error, const uint8_t* y, int64_t length);
uint64_t MaskedMaxAbsPortable(const int64_t* error, const uint8_t* y, int64_t length);
// RoundErrorRow: E = RoundToInt16(error, shift), 0 where stopped, and the row's sums
// the batch-norm gradients need.
struct ErrorRowSums {
  int64_t e = 0;         // sum of E
  int64_t ey = 0;        // sum of E y (0 for a linear stage)
  uint64_t max_abs = 0;  // largest |E|
};
ErrorRowSums RoundErrorRow(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16);
ErrorRowSums RoundErrorRowPortable(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16);
// ScaleErrorRow: d = RoundToInt16(E m, shift), dL/dacc of a channel with multiplier m.
void ScaleErrorRow(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16);
void ScaleErrorRowPortable(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16);

// root[i] = floor(sqrt(v[i])) for n values below 2^64 (ISqrt, fixed_point.h), many at
// once: Adam's per-parameter square root.
void SquareRoots(const uint64_t* v, int64_t n, uint64_t* root);
void SquareRootsPortable(const uint64_t* v, int64_t n, uint64_t* root);

// Adam's moments of n elements (docs/quant.md, "Optimizers"): each gradient taken to
// the reference, gi = Saturate(RoundShift(g, g_shift), +-2^31); then
// m = MovingAverageQ30(m, gi 2^16, c1), v = MovingAverageQ30(v, gi^2, c2), and the
// input of v's square root: v 2^root_shift where that stays below 2^62, else v.
void AdamMoments(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                 int64_t* v, uint64_t* root_input);
void AdamMomentsPortable(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                         int64_t* v, uint64_t* root_input);

// Dropout with the model's drop ratio p = drop_q31 2^-31 (Stage::dropout_drop_q31):
// feature f of sample n is kept at a training step when the hash of (seed, step, n, f)
// falls below (1 - p) 2^64, i.e. (1 - p) 2^31 shifted to the hash's 64 bits; drop_q31 = 0
// keeps everything.
bool DropoutKeeps(int32_t drop_q31, uint64_t seed, uint64_t step, int64_t n, int64_t f, int64_t features);
// keep[f] = DropoutKeeps(drop_q31, seed, step, n, f, features) for every feature of
// sample n, the step's seed mixed once.
void DropoutKeepMask(int32_t drop_q31, uint64_t seed, uint64_t step, int64_t n, int64_t features, uint8_t* keep);

// The inverted-dropout scale 1 / (1 - p) in fixed point: multiplier 2^-shift 2^exp_gain,
// multiplier 2^-shift in (1/2, 1] with 15 fraction bits (odd, or 1 with shift 0), so a
// kept uint8 value becomes RoundShift(x * multiplier, shift) <= 255 at exponent
// in_exp + exp_gain. p = 1/2 is exact: multiplier 1, shift 0, exp_gain 1.
struct DropoutScale {
  int32_t multiplier = 1;
  int shift = 0;
  int exp_gain = 0;
};
DropoutScale DropoutScaleOf(int32_t drop_q31);

}  // namespace nanotune::quant
