#pragma once
// AVX-512 VNNI forward accumulation (vpdpbusd: uint8 activations x int8 weights, 4
// products per int32 lane), bit-identical to ForwardAccumulate's portable loops: both
// compute the exact int32 sums. Compiled with its own flags (quant/CMakeLists.txt);
// call only when ActiveIsa() is Isa::kAvx512.

#include <cstdint>

#include "quant/int/int_model.h"

namespace nanotune::quant {

// Scratch bytes the VNNI conv needs for one sample of `stage`.
int64_t VnniScratchBytes(const Stage& stage);
// acc [out_c][out_pixels] for a conv stage; `scratch` of VnniScratchBytes bytes.
void ForwardAccumulateVnni(const Stage& stage, const uint8_t* x, uint8_t* scratch, int32_t* acc);

}  // namespace nanotune::quant
