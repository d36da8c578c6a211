#include "core/nn/tensor.h"

#include <algorithm>
#include <sstream>

namespace nanotune::nn {

std::string Shape::ToString() const {
  std::ostringstream out;
  out << "[" << n << ", " << c << ", " << h << ", " << w << "]";
  return out.str();
}

Tensor::Tensor(Shape shape, float value) : shape_(shape), data_(shape.count(), value) {}

void Tensor::Resize(Shape shape) {
  shape_ = shape;
  data_.resize(shape.count());
}

void Tensor::Fill(float value) { std::fill(data_.begin(), data_.end(), value); }

}  // namespace nanotune::nn
