#pragma once
// ONNX model files via Debian's libonnx. Import reads a sequential network of
// Conv / BatchNormalization / Relu / MaxPool / Flatten / Dropout / Gemm nodes (as
// PyTorch exports PULP-Frontnet) into a Model; export writes one that passes
// onnx::checker, keeping BatchNormalization nodes (not folded).

#include <string>

#include "core/nn/model.h"
#include "core/util/atomic_file.h"

namespace nanotune::nn {

// Throws std::runtime_error naming the problem: unreadable or truncated file,
// unsupported operator (by node name and op type), a tensor of the wrong shape, an
// initializer holding a NaN, an infinity, an absurd magnitude or a negative variance.
Model ImportOnnx(const std::string& path);

// Writes `model` as ONNX (opset 13): input "image" [N, c, h, w], output "pose" [N, out],
// through an AtomicFile. Throws, writing nothing, when a parameter is not finite.
void ExportOnnx(const Model& model, const std::string& path, Overwrite overwrite = Overwrite::kYes);

}  // namespace nanotune::nn
