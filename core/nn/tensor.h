#pragma once
// A dense float tensor in NCHW layout with 64-byte aligned storage. Vectors and
// matrices are tensors with h = w = 1 (N x C).

#include <cstddef>
#include <cstdint>
#include <new>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace nanotune::nn {

// A 64-byte (cache line, AVX-512 register) aligned allocator that leaves resized
// elements uninitialised: buffers that are overwritten every pass (activations,
// gradients, scratch) skip a memset.
template <typename T>
class UninitializedAllocator {
 public:
  using value_type = T;
  static constexpr std::align_val_t kAlignment{64};

  UninitializedAllocator() = default;
  template <typename U>
  UninitializedAllocator(const UninitializedAllocator<U>&) {}
  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), kAlignment)); }
  void deallocate(T* p, std::size_t) noexcept { ::operator delete(p, kAlignment); }
  template <typename U>
  bool operator==(const UninitializedAllocator<U>&) const { return true; }
  template <typename U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

struct Shape {
  int n = 0;
  int c = 0;
  int h = 1;
  int w = 1;

  int64_t count() const { return int64_t{n} * c * h * w; }
  int64_t per_sample() const { return int64_t{c} * h * w; }
  bool operator==(const Shape&) const = default;
  std::string ToString() const;  // "[n, c, h, w]"
};

class Tensor {
 public:
  using Storage = std::vector<float, UninitializedAllocator<float>>;

  Tensor() = default;
  explicit Tensor(Shape shape, float value = 0.0f);

  const Shape& shape() const { return shape_; }
  int64_t size() const { return static_cast<int64_t>(data_.size()); }
  bool empty() const { return data_.empty(); }

  float* data() { return data_.data(); }
  const float* data() const { return data_.data(); }
  float* sample(int n) { return data_.data() + n * shape_.per_sample(); }
  const float* sample(int n) const { return data_.data() + n * shape_.per_sample(); }
  float& at(int n, int c, int h, int w) {
    return data_[((int64_t{n} * shape_.c + c) * shape_.h + h) * shape_.w + w];
  }
  float at(int n, int c, int h, int w) const {
    return data_[((int64_t{n} * shape_.c + c) * shape_.h + h) * shape_.w + w];
  }
  float& operator[](int64_t i) { return data_[i]; }
  float operator[](int64_t i) const { return data_[i]; }

  Eigen::Map<Eigen::VectorXf> flat() {
    return {data_.data(), static_cast<Eigen::Index>(data_.size())};
  }
  Eigen::Map<const Eigen::VectorXf> flat() const {
    return {data_.data(), static_cast<Eigen::Index>(data_.size())};
  }

  // Changes the shape; keeps the allocation when it is large enough. Contents are unspecified.
  void Resize(Shape shape);
  void Fill(float value);

 private:
  Shape shape_;
  Storage data_;
};

}  // namespace nanotune::nn
