#include "gapmodel/run_inputs.h"

#include <stdexcept>

#include "core/nn/onnx_io.h"
#include "gapmodel/units.h"

namespace nanotune::gapmodel {

Chip ResolveChip(const std::string& soc_name, const std::string& soc_file, const std::string& dram) {
  if (!soc_file.empty() && !soc_name.empty()) {
    throw std::invalid_argument("give either --soc (" + soc_name + ") or --soc-file (" + soc_file + "), not both");
  }
  Chip chip = soc_file.empty() ? BuiltinChip(soc_name.empty() ? "gap9" : soc_name) : LoadChipFile(soc_file);
  if (!dram.empty()) chip.dram_bytes = ParseBytes(dram);
  return chip;
}

nn::ModelSpec LoadModelSpec(const std::string& onnx_path) {
  if (onnx_path.empty()) return nn::FrontnetSpec();
  return nn::ImportOnnx(onnx_path).spec;
}

}  // namespace nanotune::gapmodel
