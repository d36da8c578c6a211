#pragma once
// The deterministic inputs and expected outputs of
// ../shared/models/frontnet160x32_reference.csv (see ../shared/models/README.md).

#include <array>
#include <string>
#include <vector>

#include "core/nn/tensor.h"

namespace nanotune::test_data {

// Images n = 0..count-1 as an [count, 1, 96, 160] tensor: pixel (r, c) of image n is
// (37 r + 11 c + 101 n) mod 256, fed as a float 0..255.
nn::Tensor ReferenceInputs(int count = 4);

// Path of frontnet160x32.onnx and of its reference CSV in the shared folder.
std::string SharedModelPath();
std::string ReferenceCsvPath();

// The CSV's rows (x, y, z, phi), in the order of n.
std::vector<std::array<float, 4>> ReadReferenceOutputs();

}  // namespace nanotune::test_data
