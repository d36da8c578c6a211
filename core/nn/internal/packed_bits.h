#pragma once
// Small unsigned codes (1, 2, 4 or 8 bits each) packed into 64-bit words, row by
// row. Each row starts on a word boundary so that threads working on different rows
// (channels) never write the same word. Holds ReLU and dropout masks (1 bit) and
// max-pool argmax indices (2 bits for a 2x2 window) for the backward pass.

#include <cassert>
#include <cstdint>
#include <vector>

namespace nanotune::nn {

class PackedBits {
 public:
  // Smallest supported code width (1, 2, 4, 8) that holds values 0..max_value.
  static int BitsFor(int max_value) {
    for (int bits : {1, 2, 4, 8}) {
      if (max_value < (1 << bits)) return bits;
    }
    assert(false && "code too large for PackedBits");
    return 8;
  }

  void Resize(int64_t rows, int64_t per_row, int bits) {
    assert(bits == 1 || bits == 2 || bits == 4 || bits == 8);
    bits_ = bits;
    per_row_ = per_row;
    words_per_row_ = (per_row * bits + 63) / 64;
    words_.assign(rows * words_per_row_, 0);
  }
  void Clear() {
    words_.clear();
    words_.shrink_to_fit();
  }

  uint64_t* row(int64_t r) { return words_.data() + r * words_per_row_; }
  const uint64_t* row(int64_t r) const { return words_.data() + r * words_per_row_; }

  // Within a row.
  static uint64_t Get(const uint64_t* row, int64_t i, int bits) {
    const int64_t bit = i * bits;
    return (row[bit >> 6] >> (bit & 63)) & ((uint64_t{1} << bits) - 1);
  }

  // Sequential access within one row: cheaper than Get per code.
  class Writer {
   public:
    Writer(uint64_t* row, int bits) : out_(row), bits_(bits) {}
    void Put(uint64_t value) {
      word_ |= value << shift_;
      shift_ += bits_;
      if (shift_ == 64) {
        *out_++ = word_;
        word_ = 0;
        shift_ = 0;
      }
    }
    // Appends `count` codes at once, packed in `codes` (code k at bits k*bits_).
    // count * bits_ must be at most 32.
    void PutMany(uint64_t codes, int count) {
      const int width = count * bits_;
      word_ |= codes << shift_;
      shift_ += width;
      if (shift_ >= 64) {
        *out_++ = word_;
        shift_ -= 64;
        word_ = shift_ > 0 ? codes >> (width - shift_) : 0;
      }
    }
    // Writes the last partial word; call once at the end of the row.
    void Flush() {
      if (shift_ > 0) *out_ = word_;
    }

   private:
    uint64_t* out_;
    int bits_;
    uint64_t word_ = 0;
    int shift_ = 0;
  };
  class Reader {
   public:
    Reader(const uint64_t* row, int bits) : in_(row), bits_(bits), mask_((uint64_t{1} << bits) - 1) {}
    uint64_t Next() {
      if (shift_ == 64) {
        ++in_;
        shift_ = 0;
      }
      const uint64_t value = (*in_ >> shift_) & mask_;
      shift_ += bits_;
      return value;
    }
    // The next `count` codes packed as PutMany wrote them; count * bits_ <= 32.
    uint64_t NextMany(int count) {
      if (shift_ == 64) {
        ++in_;
        shift_ = 0;
      }
      const int width = count * bits_;
      uint64_t value = *in_ >> shift_;
      if (shift_ + width > 64) value |= in_[1] << (64 - shift_);
      shift_ += width;
      if (shift_ > 64) {
        ++in_;
        shift_ -= 64;
      }
      return value & ((uint64_t{1} << width) - 1);
    }

   private:
    const uint64_t* in_;
    int bits_;
    uint64_t mask_;
    int shift_ = 0;
  };

  int bits() const { return bits_; }
  int64_t bytes() const { return static_cast<int64_t>(words_.size() * sizeof(uint64_t)); }

 private:
  int bits_ = 1;
  int64_t per_row_ = 0;
  int64_t words_per_row_ = 0;
  std::vector<uint64_t> words_;
};

}  // namespace nanotune::nn
