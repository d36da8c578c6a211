#include "test/core_nn/reference_inputs_util.h"

#include <fstream>
#include <sstream>
#include <stdexcept>

namespace nanotune::test_data {

nn::Tensor ReferenceInputs(int count) {
  constexpr int kHeight = 96, kWidth = 160;
  nn::Tensor images({count, 1, kHeight, kWidth});
  for (int n = 0; n < count; ++n) {
    for (int r = 0; r < kHeight; ++r) {
      for (int c = 0; c < kWidth; ++c) images.at(n, 0, r, c) = static_cast<float>((37 * r + 11 * c + 101 * n) % 256);
    }
  }
  return images;
}

std::string SharedModelPath() { return std::string(NANOTUNE_SHARED_DIR) + "/models/frontnet160x32.onnx"; }

std::string ReferenceCsvPath() {
  return std::string(NANOTUNE_SHARED_DIR) + "/models/frontnet160x32_reference.csv";
}

std::vector<std::array<float, 4>> ReadReferenceOutputs() {
  std::ifstream in(ReferenceCsvPath());
  if (!in) throw std::runtime_error("cannot open " + ReferenceCsvPath());
  std::string line;
  std::getline(in, line);  // header: n,x,y,z,phi
  std::vector<std::array<float, 4>> rows;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::istringstream fields(line);
    std::string field;
    std::getline(fields, field, ',');
    if (std::stoi(field) != static_cast<int>(rows.size())) throw std::runtime_error("reference CSV out of order");
    std::array<float, 4> row{};
    for (float& value : row) {
      std::getline(fields, field, ',');
      value = std::stof(field);
    }
    rows.push_back(row);
  }
  return rows;
}

}  // namespace nanotune::test_data
