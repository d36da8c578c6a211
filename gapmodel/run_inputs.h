#pragma once
// The inputs the `cost` and `plan` commands share: which chip, which network.

#include <string>

#include "core/nn/model_spec.h"
#include "gapmodel/chip.h"

namespace nanotune::gapmodel {

// The built-in chip `soc_name`, or the chip file `soc_file` when that is non-empty
// (giving both is an error), with the DRAM size replaced by `dram` ("8MiB") when
// non-empty. Errors name the bad value.
Chip ResolveChip(const std::string& soc_name, const std::string& soc_file, const std::string& dram);

// The layer shapes of the ONNX file at `onnx_path` (nn::ImportOnnx), or
// nn::FrontnetSpec() when the path is empty.
nn::ModelSpec LoadModelSpec(const std::string& onnx_path);

}  // namespace nanotune::gapmodel
