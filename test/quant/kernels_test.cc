// The integer kernels against their textbook nested-loop definitions, and the
// requantisation against hand-computed values (docs/quant.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

#include "quant/int/fixed_point.h"
#include "core/util/cpu_isa.h"
#include "core/util/mix64.h"
#include "quant/int/kernels.h"
#include "quant/int/internal/kernels_isa.h"
#include "test/quant/random_int_model.h"

namespace nanotune::quant {
namespace {

using testing::UniformInt;

// The entries of a table of {isa, kernels...} whose level this CPU runs (a level's
// kernels are compared only where its instructions exist); a table with none fails.
template <typename Level, size_t N>
std::vector<Level> LevelsThisCpuRuns(const Level (&levels)[N]) {
  std::vector<Level> runs;
  for (const Level& level : levels) {
    if (static_cast<int>(level.isa) <= static_cast<int>(DetectedIsa())) runs.push_back(level);
  }
  if (runs.empty()) ADD_FAILURE() << "no level of the table runs on this CPU";
  return runs;
}

// out_h and out_w of a conv stage from its input, kernel, stride and padding.
void SetConvOutputSize(Stage* s) {
  s->out_h = nn::ConvOutputSize(s->in_h, s->kernel, s->stride, s->padding);
  s->out_w = nn::ConvOutputSize(s->in_w, s->kernel, s->stride, s->padding);
}

Stage RandomConv(std::mt19937_64& rng) {
  Stage s;
  s.kind = StageKind::kConv;
  s.in_c = UniformInt(rng, 1, 5);
  s.in_h = UniformInt(rng, 3, 11);
  s.in_w = UniformInt(rng, 3, 11);
  s.kernel = UniformInt(rng, 1, 3);
  s.stride = UniformInt(rng, 1, 2);
  s.padding = UniformInt(rng, 0, s.kernel / 2);
  s.out_c = UniformInt(rng, 1, 6);
  SetConvOutputSize(&s);
  testing::RandomizeParameters(s, rng);
  return s;
}

std::vector<uint8_t> RandomBytes(int64_t n, std::mt19937_64& rng) {
  std::vector<uint8_t> v(n);
  for (auto& x : v) x = static_cast<uint8_t>(rng());
  return v;
}

// Exponents whose two requantisation shifts (RoundShift by s1 = e_b - (e_in - S), then
// by s2 = e_y - e_b) take either sign, within what int64 holds for accumulators below
// 2^18 and multipliers below 2^22 (RandomizeParameters): s1 >= -6, s2 >= -4. Returns
// the input exponent.
int SetRandomRequantizeShifts(Stage& s, std::mt19937_64& rng) {
  s.scale_shift = UniformInt(rng, 14, 30);
  s.out_exp = UniformInt(rng, -6, 2);
  s.offset_exp = s.out_exp - UniformInt(rng, -4, 18);
  return s.offset_exp + s.scale_shift - UniformInt(rng, -6, 30);
}

std::vector<int16_t> RandomErrors(int64_t n, std::mt19937_64& rng) {
  std::vector<int16_t> v(n);
  for (auto& x : v) x = static_cast<int16_t>(UniformInt(rng, -32767, 32767));
  return v;
}

// x[ic][iy][ix] or 0 outside (zero padding).
int InputAt(const Stage& s, const std::vector<uint8_t>& x, int ic, int iy, int ix) {
  if (iy < 0 || iy >= s.in_h || ix < 0 || ix >= s.in_w) return 0;
  return x[(ic * s.in_h + iy) * s.in_w + ix];
}

TEST(QuantKernels, ConvForwardMatchesDefinition) {
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 40; ++trial) {
    const Stage s = RandomConv(rng);
    const std::vector<uint8_t> x = RandomBytes(s.in_count(), rng);
    std::vector<uint8_t> col(int64_t{s.taps()} * s.out_pixels());
    std::vector<int32_t> acc(s.out_count());
    ForwardAccumulatePortable(s, x.data(), col.data(), acc.data());
    for (int oc = 0; oc < s.out_c; ++oc) {
      for (int oy = 0; oy < s.out_h; ++oy) {
        for (int ox = 0; ox < s.out_w; ++ox) {
          int64_t sum = 0;
          for (int ic = 0; ic < s.in_c; ++ic) {
            for (int ky = 0; ky < s.kernel; ++ky) {
              for (int kx = 0; kx < s.kernel; ++kx) {
                const int w = s.weight[((oc * s.in_c + ic) * s.kernel + ky) * s.kernel + kx];
                sum += w * InputAt(s, x, ic, oy * s.stride - s.padding + ky, ox * s.stride - s.padding + kx);
              }
            }
          }
          ASSERT_EQ(acc[(oc * s.out_h + oy) * s.out_w + ox], sum) << "trial " << trial;
        }
      }
    }
  }
}

TEST(QuantKernels, VnniForwardIsBitIdenticalToThePortableLoops) {
  if (DetectedIsa() != Isa::kAvx512) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  std::mt19937_64 rng(6);
  for (int trial = 0; trial < 300; ++trial) {
    Stage s = RandomConv(rng);
    if (trial % 3 == 0) {  // wider layers: several tap groups and pixel blocks, odd tails
      s.in_c = UniformInt(rng, 3, 17);
      s.out_c = UniformInt(rng, 1, 20);  // several tiles of 8 channels, and a partial one
      testing::RandomizeParameters(s, rng);
    }
    if (trial % 3 == 1) {  // the direct conv's shapes: 4k channels, rows of several chunks
      s.in_c = 4 * UniformInt(rng, 1, 4);
      s.in_h = UniformInt(rng, 1, 14);
      s.in_w = UniformInt(rng, 1, 45);
      s.kernel = UniformInt(rng, 1, std::min({5, s.in_h + 2 * 2, s.in_w + 2 * 2}));
      s.padding = UniformInt(rng, 0, s.kernel / 2);
      s.kernel = std::min({s.kernel, s.in_h + 2 * s.padding, s.in_w + 2 * s.padding});
      s.out_c = UniformInt(rng, 1, 20);
      SetConvOutputSize(&s);
      testing::RandomizeParameters(s, rng);
    }
    if (trial % 2 == 1) {  // the kernels pack the weights themselves
      s.weight_words.clear();
      s.channel_words.clear();
    }
    const std::vector<uint8_t> x = RandomBytes(s.in_count(), rng);
    std::vector<uint8_t> col(int64_t{s.taps()} * s.out_pixels()), scratch(VnniScratchBytesAvx512(s));
    std::vector<int32_t> portable(s.out_count()), vnni(s.out_count(), -1);
    ForwardAccumulatePortable(s, x.data(), col.data(), portable.data());
    ForwardAccumulateVnni(s, x.data(), scratch.data(), vnni.data());
    ASSERT_EQ(vnni, portable) << "trial " << trial << ": " << s.in_c << "x" << s.in_h << "x" << s.in_w << " k"
                              << s.kernel << " s" << s.stride;
    // Fused with the requantisation: the baseline requantisation of the same sums.
    const int in_exp = SetRandomRequantizeShifts(s, rng);
    std::vector<uint8_t> expected(s.out_count()), fused(s.out_count(), 3), alone(s.out_count(), 4);
    std::vector<uint8_t> expected_pass(s.out_count()), fused_pass(s.out_count(), 5);
    RequantizeConvPortable(s, portable.data(), in_exp, expected.data(), expected_pass.data());
    ForwardConvVnni(s, x.data(), in_exp, scratch.data(), fused.data(), fused_pass.data());
    ForwardConvVnni(s, x.data(), in_exp, scratch.data(), alone.data(), nullptr);
    ASSERT_EQ(fused, expected) << "trial " << trial;
    ASSERT_EQ(alone, expected) << "trial " << trial;
    ASSERT_EQ(fused_pass, expected_pass) << "trial " << trial;
  }
}

Stage RandomLinear(std::mt19937_64& rng) {
  Stage s;
  s.kind = StageKind::kLinear;
  s.in_c = UniformInt(rng, 1, 300);
  s.in_h = s.in_w = s.kernel = s.stride = 1;
  s.out_c = UniformInt(rng, 1, 6);
  s.out_h = s.out_w = 1;
  testing::RandomizeParameters(s, rng);
  return s;
}

// Each level's im2col, forward, input gradient and weight gradient against the
// baseline loops, on random shapes that exercise every vector tail, stride and
// padding, and on errors at the int16 extremes. The gradients run on a group of
// samples side by side, as the trainer calls them, and must equal the samples one by
// one.
TEST(QuantKernels, EveryLevelGivesTheBaselineBits) {
  struct Level {
    Isa isa;
    void (*im2col)(const Stage&, const uint8_t*, uint8_t*);
    void (*forward)(const Stage&, const uint8_t*, uint8_t*, int32_t*);
    void (*input_gradient)(const Stage&, const int16_t*, int, int32_t*, int64_t*, const uint8_t*, uint64_t*);
    void (*weight_gradient)(const int16_t*, const uint8_t*, int, int, int64_t, int64_t*);
  };
  const Level levels[] = {
      {Isa::kPortable, Im2ColPortable, ForwardAccumulatePortable, InputGradientGroupPortable,
       AccumulateWeightGradientRowsPortable},
      {Isa::kAvx2, Im2ColAvx2, ForwardAccumulateAvx2, InputGradientGroupAvx2, WeightGradientRowsAvx2},
      {Isa::kAvx512, Im2ColAvx512, ForwardAccumulateAvx512, InputGradientGroupAvx512, WeightGradientRowsAvx512}};
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(11);
    for (int trial = 0; trial < 150; ++trial) {
      Stage s = trial % 5 == 4 ? RandomLinear(rng) : RandomConv(rng);
      if (trial % 3 == 0 && s.kind == StageKind::kConv) {  // wider and larger: several vectors a row
        s.in_c = UniformInt(rng, 3, 9);
        s.in_h = UniformInt(rng, 12, 40);
        s.in_w = UniformInt(rng, 12, 70);
        s.out_c = UniformInt(rng, 1, 9);
        SetConvOutputSize(&s);
        testing::RandomizeParameters(s, rng);
      }
      if (trial % 2 == 1) s.transposed_pairs.clear();  // the input gradient packs its weights itself
      const int count = UniformInt(rng, 1, 4);
      const int taps = s.taps(), pixels = s.out_pixels();
      const int64_t length = int64_t{count} * pixels, in_count = s.in_count(), out_count = s.out_count();
      const std::vector<uint8_t> x = RandomBytes(count * in_count, rng);
      std::vector<int16_t> d = RandomErrors(count * out_count, rng);  // [sample][out_c][pixels]
      if (trial % 4 == 1) {
        for (auto& v : d) v = (v & 1) ? 32767 : -32767;  // the largest products
      }
      const std::string shape = "trial " + std::to_string(trial) + " level " + std::string(IsaName(level.isa)) +
                                ", " + std::to_string(count) + " samples";
      // Per sample, with the baseline loops: the expected values.
      std::vector<uint8_t> col(int64_t{taps} * pixels), col_rows(taps * length);
      std::vector<int64_t> g(int64_t{s.out_c} * taps, 5), dx(count * in_count);
      // Scratch for every level's kernel, whichever level the suite runs at.
      const int64_t scratch_count = DetectedIsa() == Isa::kAvx512
                                        ? std::max(InputGradientScratch(s, count), InputGradientScratchAvx512(s, count))
                                        : InputGradientScratch(s, count);
      std::vector<int32_t> dcol(scratch_count);
      for (int j = 0; j < count; ++j) {
        const uint8_t* xj = x.data() + j * in_count;
        const int16_t* dj = d.data() + j * out_count;
        if (s.kind == StageKind::kConv) {
          Im2ColPortable(s, xj, col.data());
          std::vector<uint8_t> level_col(col.size(), 7);
          level.im2col(s, xj, level_col.data());
          ASSERT_EQ(level_col, col) << shape;
        }
        std::vector<uint8_t> scratch(col.size() + 1);
        std::vector<int32_t> acc(out_count), level_acc(out_count, 9);
        ForwardAccumulatePortable(s, xj, scratch.data(), acc.data());
        level.forward(s, xj, scratch.data(), level_acc.data());
        ASSERT_EQ(level_acc, acc) << shape;
        const uint8_t* input = s.kind == StageKind::kConv ? col.data() : xj;
        AccumulateWeightGradientRowsPortable(dj, input, s.out_c, taps, pixels, g.data());
        InputGradientGroupPortable(s, dj, 1, dcol.data(), dx.data() + j * in_count);
        for (int t = 0; t < taps; ++t) {
          for (int p = 0; p < pixels; ++p) col_rows[t * length + int64_t{j} * pixels + p] = input[int64_t{t} * pixels + p];
        }
      }
      // The group, side by side: [out_c][samples x pixels] and [taps][samples x pixels].
      std::vector<int16_t> d_rows(s.out_c * length);
      for (int c = 0; c < s.out_c; ++c) {
        for (int j = 0; j < count; ++j) {
          for (int p = 0; p < pixels; ++p) {
            d_rows[c * length + int64_t{j} * pixels + p] = d[j * out_count + int64_t{c} * pixels + p];
          }
        }
      }
      std::vector<int64_t> level_g(g.size(), 5), level_dx(dx.size(), -3);
      level.weight_gradient(d_rows.data(), col_rows.data(), s.out_c, taps, length, level_g.data());
      ASSERT_EQ(level_g, g) << shape;
      level.input_gradient(s, d_rows.data(), count, dcol.data(), level_dx.data(), nullptr, nullptr);
      ASSERT_EQ(level_dx, dx) << shape;
      // With the norm of the written error, masked by a front stage's outputs (a third
      // zeros), or by nothing.
      std::vector<uint8_t> mask = RandomBytes(count * in_count, rng);
      for (auto& m : mask) m = m % 3 == 0 ? 0 : m;
      uint64_t masked = 1, unmasked = 1;
      std::fill(level_dx.begin(), level_dx.end(), -3);
      level.input_gradient(s, d_rows.data(), count, dcol.data(), level_dx.data(), mask.data(), &masked);
      ASSERT_EQ(level_dx, dx) << shape;
      ASSERT_EQ(masked, MaskedMaxAbsPortable(dx.data(), mask.data(), count * in_count)) << shape;
      level.input_gradient(s, d_rows.data(), count, dcol.data(), level_dx.data(), nullptr, &unmasked);
      ASSERT_EQ(unmasked, MaskedMaxAbsPortable(dx.data(), nullptr, count * in_count)) << shape;
    }
  }
}

// Stages wider than the random ones above, where the level kernels change tiles and
// passes: over 1024 taps (the AVX2 forward's second pass over its accumulators), output
// channel counts across its 6-channel and the gradients' 4-channel tiles, strides 1 to
// 3 with odd widths, and sample groups whose rows end inside a 256-long chunk. The
// forward, input gradient and weight gradient of each level against the baseline
// loops, on exact-size buffers.
TEST(QuantKernels, EveryLevelGivesTheBaselineBitsOnWideStages) {
  struct Level {
    Isa isa;
    void (*forward)(const Stage&, const uint8_t*, uint8_t*, int32_t*);
    void (*input_gradient)(const Stage&, const int16_t*, int, int32_t*, int64_t*, const uint8_t*, uint64_t*);
    void (*weight_gradient)(const int16_t*, const uint8_t*, int, int, int64_t, int64_t*);
  };
  const Level levels[] = {{Isa::kAvx2, ForwardAccumulateAvx2, InputGradientGroupAvx2, WeightGradientRowsAvx2},
                          {Isa::kAvx512, ForwardAccumulateAvx512, InputGradientGroupAvx512, WeightGradientRowsAvx512}};
  std::mt19937_64 rng(13);
  for (int trial = 0; trial < 12; ++trial) {
    Stage s;
    s.kind = StageKind::kConv;
    s.in_c = trial % 2 == 0 ? UniformInt(rng, 114, 140) : UniformInt(rng, 3, 21);  // 9 taps each
    s.kernel = 3;
    s.stride = 1 + trial % 3;
    s.padding = UniformInt(rng, 0, 1);
    s.in_h = UniformInt(rng, 5, 13);
    s.in_w = UniformInt(rng, 5, 31);
    s.out_c = UniformInt(rng, 5, 19);
    SetConvOutputSize(&s);
    testing::RandomizeParameters(s, rng);
    const int count = UniformInt(rng, 1, 5);
    const int taps = s.taps(), pixels = s.out_pixels();
    const int64_t length = int64_t{count} * pixels, in_count = s.in_count();
    const std::vector<uint8_t> x = RandomBytes(in_count, rng), col_rows = RandomBytes(taps * length, rng);
    const std::vector<int16_t> d = RandomErrors(s.out_c * length, rng);  // [out_c][samples x pixels]
    std::vector<uint8_t> col(int64_t{taps} * pixels);
    std::vector<int32_t> acc(s.out_count());
    ForwardAccumulatePortable(s, x.data(), col.data(), acc.data());
    std::vector<int64_t> g(int64_t{s.out_c} * taps, 5), dx(count * in_count);
    std::vector<int32_t> dcol(InputGradientScratch(s, count));
    AccumulateWeightGradientRowsPortable(d.data(), col_rows.data(), s.out_c, taps, length, g.data());
    InputGradientGroupPortable(s, d.data(), count, dcol.data(), dx.data());
    for (const Level& level : LevelsThisCpuRuns(levels)) {
      const std::string shape = "trial " + std::to_string(trial) + " level " + std::string(IsaName(level.isa)) +
                                ", " + std::to_string(taps) + " taps, " + std::to_string(s.out_c) + " channels";
      std::vector<int32_t> level_acc(acc.size(), 9);
      level.forward(s, x.data(), col.data(), level_acc.data());
      ASSERT_EQ(level_acc, acc) << shape;
      std::vector<int64_t> level_g(g.size(), 5), level_dx(dx.size(), -3);
      level.weight_gradient(d.data(), col_rows.data(), s.out_c, taps, length, level_g.data());
      ASSERT_EQ(level_g, g) << shape;
      const int64_t scratch_count = level.isa == Isa::kAvx512 ? InputGradientScratchAvx512(s, count)
                                                             : InputGradientScratch(s, count);
      std::vector<int32_t> level_scratch(std::max<int64_t>(scratch_count, InputGradientScratch(s, count)));
      level.input_gradient(s, d.data(), count, level_scratch.data(), level_dx.data(), nullptr, nullptr);
      ASSERT_EQ(level_dx, dx) << shape;
    }
  }
}

TEST(QuantKernels, ConvInputGradientIsTheTransposeOfTheForward) {
  // <d, conv(x)> = <dx, x> for every x: check with x = each unit vector.
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 25; ++trial) {
    const Stage s = RandomConv(rng);
    const std::vector<int16_t> d = RandomErrors(s.out_count(), rng);
    std::vector<int64_t> dx(s.in_count());
    std::vector<int32_t> dcol(InputGradientScratch(s, 1));
    InputGradientGroup(s, d.data(), 1, dcol.data(), dx.data());
    for (int ic = 0; ic < s.in_c; ++ic) {
      for (int iy = 0; iy < s.in_h; ++iy) {
        for (int ix = 0; ix < s.in_w; ++ix) {
          int64_t expected = 0;
          for (int oc = 0; oc < s.out_c; ++oc) {
            for (int oy = 0; oy < s.out_h; ++oy) {
              for (int ox = 0; ox < s.out_w; ++ox) {
                const int ky = iy - (oy * s.stride - s.padding), kx = ix - (ox * s.stride - s.padding);
                if (ky < 0 || ky >= s.kernel || kx < 0 || kx >= s.kernel) continue;
                expected += int64_t{s.weight[((oc * s.in_c + ic) * s.kernel + ky) * s.kernel + kx]} *
                            d[(oc * s.out_h + oy) * s.out_w + ox];
              }
            }
          }
          ASSERT_EQ(dx[(ic * s.in_h + iy) * s.in_w + ix], expected) << "trial " << trial;
        }
      }
    }
  }
}

TEST(QuantKernels, ConvWeightGradientMatchesDefinition) {
  std::mt19937_64 rng(3);
  for (int trial = 0; trial < 25; ++trial) {
    const Stage s = RandomConv(rng);
    const std::vector<uint8_t> x = RandomBytes(s.in_count(), rng);
    const std::vector<int16_t> d = RandomErrors(s.out_count(), rng);
    std::vector<uint8_t> col(int64_t{s.taps()} * s.out_pixels());
    Im2Col(s, x.data(), col.data());
    std::vector<int64_t> g(int64_t{s.out_c} * s.taps(), 7);  // accumulates onto what is there
    AccumulateWeightGradientRows(d.data(), col.data(), s.out_c, s.taps(), s.out_pixels(), g.data());
    for (int oc = 0; oc < s.out_c; ++oc) {
      for (int ic = 0; ic < s.in_c; ++ic) {
        for (int ky = 0; ky < s.kernel; ++ky) {
          for (int kx = 0; kx < s.kernel; ++kx) {
            int64_t expected = 7;
            for (int oy = 0; oy < s.out_h; ++oy) {
              for (int ox = 0; ox < s.out_w; ++ox) {
                expected += int64_t{d[(oc * s.out_h + oy) * s.out_w + ox]} *
                            InputAt(s, x, ic, oy * s.stride - s.padding + ky, ox * s.stride - s.padding + kx);
              }
            }
            ASSERT_EQ(g[oc * s.taps() + (ic * s.kernel + ky) * s.kernel + kx], expected);
          }
        }
      }
    }
  }
}

TEST(QuantKernels, WeightGradientIsExactWhereInt32WouldOverflow) {
  // 12,288 pixels of 32767 * 255: the exact sum needs 37 bits, and a kernel's int32
  // partial sums (4096 products a lane chunk at AVX-512) sit at their limit.
  Stage s;
  s.kind = StageKind::kConv;
  s.in_c = s.out_c = 1;
  s.in_h = s.out_h = 96;
  s.in_w = s.out_w = 128;
  s.weight_master = {65536};
  RefreshWeights(s);
  std::vector<uint8_t> col(12288, 255);
  std::vector<int16_t> d(12288, 32767);
  std::vector<int64_t> g(1, 0);
  AccumulateWeightGradientRows(d.data(), col.data(), s.out_c, s.taps(), s.out_pixels(), g.data());
  EXPECT_EQ(g[0], int64_t{12288} * 32767 * 255);
  std::vector<int16_t> negative(12288, -32767);
  AccumulateWeightGradientRows(negative.data(), col.data(), s.out_c, s.taps(), s.out_pixels(), g.data());
  EXPECT_EQ(g[0], 0);
  // Rows short enough for AVX-512's all-lanes-at-once sum (up to 512), at its bound.
  for (int64_t length : {256, 511, 512}) {
    std::vector<int64_t> short_g(1, 0);
    AccumulateWeightGradientRows(d.data(), col.data(), 1, 1, length, short_g.data());
    EXPECT_EQ(short_g[0], length * 32767 * 255) << length;
  }
}

// The input gradient at the int32 bound of its kernels: 512 output channels (the most
// CheckIntModel allows) of weight 127 and errors of 32767, whose per-tap sum is within
// 1% of 2^31, summed over 9 taps to 35 bits.
TEST(QuantKernels, InputGradientIsExactAtTheInt32Bound) {
  Stage s;
  s.kind = StageKind::kConv;
  s.in_c = 1;
  s.out_c = 512;
  s.in_h = s.in_w = s.out_h = s.out_w = 4;
  s.kernel = 3;
  s.padding = 1;
  s.weight_master.assign(int64_t{s.out_c} * s.taps(), 127 * 65536);
  RefreshWeights(s);
  const std::vector<int16_t> d(s.out_count(), 32767);
  std::vector<int64_t> dx(s.in_count(), -1);
  std::vector<int32_t> scratch(InputGradientScratch(s, 1));
  InputGradientGroup(s, d.data(), 1, scratch.data(), dx.data());
  const int64_t per_tap = int64_t{512} * 127 * 32767;
  EXPECT_EQ(dx[0], 4 * per_tap);       // a corner: 4 taps reach it
  EXPECT_EQ(dx[1 * 4 + 1], 9 * per_tap);  // inside: all 9
}

TEST(QuantKernels, RequantizeHandComputed) {
  Stage s;
  s.kind = StageKind::kConv;
  s.out_c = 1;
  s.multiplier = {5};
  s.scale_shift = 2;  // m = 5/4
  s.offset = {1};
  s.offset_exp = -1;  // b = 1/2
  s.out_exp = 0;
  // acc 3: 3 * 5/4 = 3.75 = 7.5 half-units -> 8 (tie up); + 1 -> 9 half-units = 4.5 -> 5.
  EXPECT_EQ(Requantize(s, 0, 3, 0), 5);
  // acc -3: -7.5 -> -7 (tie toward +inf); + 1 -> -6 half-units = -3.
  EXPECT_EQ(Requantize(s, 0, -3, 0), -3);
  // Input exponent 1 (after dropout) doubles the product: 7.5 -> 15 half-units + 1 = 8.
  EXPECT_EQ(Requantize(s, 0, 3, 1), 8);
  std::vector<int32_t> acc = {-3, 3, 1000};
  s.out_h = 1;
  s.out_w = 3;
  std::vector<uint8_t> y(3);
  RequantizeConv(s, acc.data(), 0, y.data());
  EXPECT_EQ(y[0], 0);    // ReLU
  EXPECT_EQ(y[1], 5);
  EXPECT_EQ(y[2], 255);  // saturation (1250.5 -> 255)

  // relu_pass: with b = -4 quarter-units and y in units (second shift 2), acc 1 gives
  // 5 - 4 = 1 quarter-unit: positive, rounds to y = 0, but the ReLU passes it.
  s.offset = {-4};
  s.offset_exp = -2;
  acc = {0, 1, 2};
  std::vector<uint8_t> pass(3);
  RequantizeConv(s, acc.data(), 0, y.data(), pass.data());
  EXPECT_EQ(y, (std::vector<uint8_t>{0, 0, 2}));     // -4 -> 0; 1 -> 0; 6 quarters -> 2 (tie up)
  EXPECT_EQ(pass, (std::vector<uint8_t>{0, 1, 2}));  // 1 where only the rounding made it 0
}

TEST(QuantKernels, RequantizeWithinHalfAStepOfTheRealValue) {
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 2000; ++trial) {
    Stage s;
    s.out_c = 1;
    s.multiplier = {UniformInt(rng, -(1 << 24), 1 << 24)};
    s.scale_shift = UniformInt(rng, 20, 34);
    s.out_exp = UniformInt(rng, -6, 2);
    s.offset_exp = s.out_exp - 16;
    s.offset = {UniformInt(rng, -(1 << 22), 1 << 22)};
    const int in_exp = UniformInt(rng, -4, 2);
    const int32_t acc = UniformInt(rng, -(1 << 18), 1 << 18);
    const long double real = std::ldexp(static_cast<long double>(acc) * s.multiplier[0], in_exp - s.scale_shift) +
                             std::ldexp(static_cast<long double>(s.offset[0]), s.offset_exp);
    const long double in_steps = std::ldexp(real, -s.out_exp);
    // Two roundings: half a step of the offset grid (2^-16) plus half an output step.
    EXPECT_NEAR(static_cast<long double>(Requantize(s, 0, acc, in_exp)), in_steps, 0.5 + 1.0 / 65536);
  }
}

TEST(QuantKernels, MaxPoolForwardAndBackward) {
  Stage s;
  s.kind = StageKind::kMaxPool;
  s.in_c = s.out_c = 1;
  s.in_h = s.in_w = 4;
  s.out_h = s.out_w = 2;
  s.kernel = s.stride = 2;
  const std::vector<uint8_t> x = {1, 9, 3, 3,  //
                                  4, 2, 3, 3,  //
                                  0, 0, 5, 7,  //
                                  0, 0, 7, 6};
  std::vector<uint8_t> y(4), argmax(4);
  MaxPoolForward(s, x.data(), y.data(), argmax.data());
  EXPECT_EQ(y, (std::vector<uint8_t>{9, 3, 0, 7}));
  EXPECT_EQ(argmax, (std::vector<uint8_t>{1, 0, 0, 1}));  // ties: first in row-major order
  const std::vector<int64_t> dy = {10, 20, 30, 40};
  std::vector<int64_t> dx(16, 99);  // every input is written, whatever was there
  MaxPoolBackward(s, dy.data(), argmax.data(), dx.data());
  EXPECT_EQ(dx, (std::vector<int64_t>{0, 10, 20, 0, 0, 0, 0, 0, 30, 0, 0, 40, 0, 0, 0, 0}));

  // Overlapping windows (3x3, stride 2, on 5x5) add up where they share a maximum.
  Stage overlap = s;
  overlap.in_h = overlap.in_w = 5;
  overlap.kernel = 3;
  overlap.stride = 2;
  const std::vector<uint8_t> x5 = {0, 0, 0, 0, 0,  //
                                   0, 0, 0, 0, 0,  //
                                   0, 0, 9, 0, 0,  //
                                   0, 0, 0, 0, 8,  //
                                   0, 0, 0, 0, 0};
  MaxPoolForward(overlap, x5.data(), y.data(), argmax.data());
  EXPECT_EQ(y, (std::vector<uint8_t>{9, 9, 9, 9}));  // all four windows hold the centre
  std::vector<int64_t> dx5(25, 99);
  MaxPoolBackward(overlap, dy.data(), argmax.data(), dx5.data());
  std::vector<int64_t> expected(25, 0);
  expected[12] = 10 + 20 + 30 + 40;
  EXPECT_EQ(dx5, expected);
}

// Each level's requantisation (against Requantize, element by element, clamped) and
// max pool (against the window maximum and its first position) on random shapes, with
// shifts of either sign around the offset.
TEST(QuantKernels, RequantizeAndMaxPoolGiveTheDefinitionsBitsAtEveryLevel) {
  struct Level {
    Isa isa;
    void (*requantize)(const Stage&, const int32_t*, int, uint8_t*, uint8_t*);
    void (*max_pool)(const Stage&, const uint8_t*, uint8_t*, uint8_t*);
  };
  const Level levels[] = {{Isa::kPortable, RequantizeConvPortable, MaxPoolForwardPortable},
                          {Isa::kAvx2, RequantizeConvAvx2, MaxPoolForwardAvx2},
                          {Isa::kAvx512, RequantizeConvAvx512, MaxPoolForwardAvx512}};
  int64_t total_rounded_to_zero = 0;
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(23);
    for (int trial = 0; trial < 200; ++trial) {
      const std::string where = "trial " + std::to_string(trial) + " level " + std::string(IsaName(level.isa));
      Stage conv = RandomConv(rng);
      const int in_exp = SetRandomRequantizeShifts(conv, rng);
      std::vector<int32_t> acc(conv.out_count());
      for (auto& a : acc) a = UniformInt(rng, -(1 << 17), 1 << 17);
      std::vector<uint8_t> y(conv.out_count(), 77), pass(conv.out_count(), 78), y_alone(conv.out_count(), 79);
      level.requantize(conv, acc.data(), in_exp, y.data(), pass.data());
      level.requantize(conv, acc.data(), in_exp, y_alone.data(), nullptr);
      ASSERT_EQ(y_alone, y) << where;
      int64_t rounded_to_zero = 0;
      for (int64_t i = 0; i < conv.out_count(); ++i) {
        const int c = static_cast<int>(i / conv.out_pixels());
        const int64_t v = Requantize(conv, c, acc[i], in_exp);
        ASSERT_EQ(y[i], std::clamp<int64_t>(v, 0, 255)) << where << ", output " << i;
        // The value before the rounding to 2^out_exp (docs/quant.md, "Forward").
        const int64_t before = RoundShift<int64_t>(int64_t{acc[i]} * conv.multiplier[c],
                                                   conv.offset_exp - (in_exp - conv.scale_shift)) + conv.offset[c];
        ASSERT_EQ(pass[i], y[i] > 0 ? y[i] : (before > 0 ? 1 : 0)) << where << ", output " << i;
        rounded_to_zero += y[i] == 0 && before > 0;
      }
      total_rounded_to_zero += rounded_to_zero;

      Stage pool;
      pool.kind = StageKind::kMaxPool;
      pool.in_c = pool.out_c = UniformInt(rng, 1, 4);
      pool.kernel = UniformInt(rng, 1, 3);
      pool.stride = UniformInt(rng, 1, 3);
      pool.in_h = UniformInt(rng, pool.kernel, 12);
      pool.in_w = UniformInt(rng, pool.kernel, 70);
      pool.out_h = (pool.in_h - pool.kernel) / pool.stride + 1;
      pool.out_w = (pool.in_w - pool.kernel) / pool.stride + 1;
      std::vector<uint8_t> x = RandomBytes(pool.in_count(), rng);
      if (trial % 2 == 0) {
        for (auto& v : x) v &= 3;  // many ties
      }
      std::vector<uint8_t> best(pool.out_count(), 1), index(pool.out_count(), 99), alone(pool.out_count(), 2);
      level.max_pool(pool, x.data(), best.data(), index.data());
      level.max_pool(pool, x.data(), alone.data(), nullptr);
      ASSERT_EQ(alone, best) << where;
      for (int c = 0; c < pool.out_c; ++c) {
        for (int oy = 0; oy < pool.out_h; ++oy) {
          for (int ox = 0; ox < pool.out_w; ++ox) {
            int expected = -1, expected_index = 0;
            for (int t = 0; t < pool.kernel * pool.kernel; ++t) {
              const int iy = oy * pool.stride + t / pool.kernel, ix = ox * pool.stride + t % pool.kernel;
              const int v = x[(c * pool.in_h + iy) * pool.in_w + ix];
              if (v > expected) {
                expected = v;
                expected_index = t;
              }
            }
            const int o = (c * pool.out_h + oy) * pool.out_w + ox;
            ASSERT_EQ(best[o], expected) << where << ", output " << o;
            ASSERT_EQ(index[o], expected_index) << where << ", output " << o;
          }
        }
      }
    }
  }
  EXPECT_GT(total_rounded_to_zero, 0);  // the shifts do make positive values round to 0
}

// Each level's error-row kernels against RoundToInt16 element by element: the masked
// norm, the rounding with its sums, and the scaling by a multiplier, on rows of every
// tail length, with errors near the int64 range's useful ends and many ReLU zeros.
TEST(QuantKernels, ErrorRowKernelsGiveTheDefinitionsBitsAtEveryLevel) {
  struct Level {
    Isa isa;
    uint64_t (*max_abs)(const int64_t*, const uint8_t*, int64_t);
    ErrorRowSums (*round)(const int64_t*, const uint8_t*, int64_t, int, int16_t*);
    void (*scale)(const int16_t*, int64_t, int, int64_t, int16_t*);
  };
  const Level levels[] = {{Isa::kPortable, MaskedMaxAbsPortable, RoundErrorRowPortable, ScaleErrorRowPortable},
                          {Isa::kAvx2, MaskedMaxAbsAvx2, RoundErrorRowAvx2, ScaleErrorRowAvx2},
                          {Isa::kAvx512, MaskedMaxAbsAvx512, RoundErrorRowAvx512, ScaleErrorRowAvx512}};
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(31);
    for (int trial = 0; trial < 300; ++trial) {
      const std::string where = "trial " + std::to_string(trial) + " level " + std::string(IsaName(level.isa));
      const int64_t length = UniformInt(rng, 1, 200);
      const int bits = UniformInt(rng, 1, 50);
      std::vector<int64_t> error(length);
      for (auto& v : error) v = static_cast<int64_t>(rng() >> (64 - bits)) * (rng() % 2 == 0 ? 1 : -1);
      std::vector<uint8_t> y = RandomBytes(length, rng);
      for (auto& v : y) v = (v % 3 == 0) ? 0 : v;
      const bool linear = trial % 4 == 3;  // no ReLU mask
      const uint8_t* mask = linear ? nullptr : y.data();

      uint64_t expected_max = 0;
      for (int64_t i = 0; i < length; ++i) {
        if (linear || y[i] != 0) expected_max = std::max(expected_max, AbsU(error[i]));
      }
      ASSERT_EQ(level.max_abs(error.data(), mask, length), expected_max) << where;

      // Norm16's shift, or one to two bits short of it (saturation), or none.
      const int shift = trial % 5 == 0 ? 0 : std::max(0, ShiftToFit(expected_max, 15) - UniformInt(rng, 0, 2));
      std::vector<int16_t> e16(length, 5);
      const ErrorRowSums sums = level.round(error.data(), mask, length, shift, e16.data());
      int64_t sum_e = 0, sum_ey = 0;
      uint64_t largest = 0;
      for (int64_t i = 0; i < length; ++i) {
        const int16_t e = linear || y[i] != 0 ? RoundToInt16(error[i], shift) : int16_t{0};
        ASSERT_EQ(e16[i], e) << where << ", element " << i;
        sum_e += e;
        sum_ey += linear ? 0 : int64_t{e} * y[i];
        largest = std::max<uint64_t>(largest, AbsU(e));
      }
      EXPECT_EQ(sums.e, sum_e) << where;
      EXPECT_EQ(sums.ey, sum_ey) << where;
      EXPECT_EQ(sums.max_abs, largest) << where;

      const int64_t m = static_cast<int64_t>(rng() >> 33) - (int64_t{1} << 30);  // [-2^30, 2^30)
      const int scale_shift = UniformInt(rng, 0, 40);
      std::vector<int16_t> d16(length, 3);
      level.scale(e16.data(), m, scale_shift, length, d16.data());
      for (int64_t i = 0; i < length; ++i) {
        ASSERT_EQ(d16[i], RoundToInt16(int64_t{e16[i]} * m, scale_shift)) << where << ", element " << i;
      }
    }
  }
}

// Each level's unpooling of a tiling pool's error against MaxPoolBackward (int64), on
// the 2x2 windows the kernels special-case and on 3x3 ones.
TEST(QuantKernels, UnpoolGivesMaxPoolBackwardsValuesAtEveryLevel) {
  struct Level {
    Isa isa;
    void (*unpool)(const Stage&, const int16_t*, const uint8_t*, int16_t*);
  };
  const Level levels[] = {
      {Isa::kPortable, MaxPoolUnpoolPortable}, {Isa::kAvx2, MaxPoolUnpoolAvx2}, {Isa::kAvx512, MaxPoolUnpoolAvx512}};
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(37);
    for (int trial = 0; trial < 60; ++trial) {
      Stage pool;
      pool.kind = StageKind::kMaxPool;
      pool.in_c = pool.out_c = UniformInt(rng, 1, 4);
      pool.kernel = pool.stride = trial % 3 == 2 ? 3 : 2;
      pool.out_h = UniformInt(rng, 1, 9);
      pool.out_w = UniformInt(rng, 1, 45);
      pool.in_h = pool.out_h * pool.kernel;
      pool.in_w = pool.out_w * pool.kernel;
      ASSERT_TRUE(PoolTilesItsInput(pool));
      const std::vector<uint8_t> x = RandomBytes(pool.in_count(), rng);
      std::vector<uint8_t> y(pool.out_count()), argmax(pool.out_count());
      MaxPoolForwardPortable(pool, x.data(), y.data(), argmax.data());
      const std::vector<int16_t> dy = RandomErrors(pool.out_count(), rng);
      const std::vector<int64_t> dy64(dy.begin(), dy.end());
      std::vector<int64_t> expected(pool.in_count());
      MaxPoolBackward(pool, dy64.data(), argmax.data(), expected.data());
      std::vector<int16_t> dx(pool.in_count(), 7);
      level.unpool(pool, dy.data(), argmax.data(), dx.data());
      ASSERT_EQ(std::vector<int64_t>(dx.begin(), dx.end()), expected)
          << "trial " << trial << " level " << IsaName(level.isa);
    }
  }
}

TEST(QuantKernels, DropoutKeepsAboutHalfAndDependsOnEveryIndex) {
  constexpr int32_t kHalf = int32_t{1} << 30;  // p = 1/2 in Q31
  int kept = 0;
  for (int f = 0; f < 10000; ++f) kept += DropoutKeeps(kHalf, 7, 3, 1, f, 10000);
  EXPECT_NEAR(kept, 5000, 250);
  int same_step = 0, same_sample = 0;
  for (int f = 0; f < 1000; ++f) {
    same_step += DropoutKeeps(kHalf, 7, 3, 1, f, 1000) == DropoutKeeps(kHalf, 7, 4, 1, f, 1000);
    same_sample += DropoutKeeps(kHalf, 7, 3, 1, f, 1000) == DropoutKeeps(kHalf, 7, 3, 2, f, 1000);
  }
  EXPECT_NEAR(same_step, 500, 80);
  EXPECT_NEAR(same_sample, 500, 80);
}

// A sample's mask is the documented rule (kernels.h) for each of its features, the hash
// of (seed, step, sample n, feature f) below (1 - p) 2^64, at every ratio the float
// path's models use.
TEST(QuantKernels, DropoutKeepMaskIsTheRuleForEveryFeatureOfTheSample) {
  constexpr int64_t kFeatures = 1920;
  for (const int32_t drop_q31 : {int32_t{0}, int32_t{429496730}, int32_t{1} << 30, int32_t{1932735283}}) {
    std::vector<uint8_t> keep(kFeatures, 7);
    DropoutKeepMask(drop_q31, 11, 5, 3, kFeatures, keep.data());
    const uint64_t below = (uint64_t{1u << 31} - static_cast<uint64_t>(drop_q31)) << 33;
    for (int64_t f = 0; f < kFeatures; ++f) {
      const bool rule = drop_q31 == 0 || Mix64(MixSeed(11, 5) + static_cast<uint64_t>(3 * kFeatures + f)) < below;
      ASSERT_EQ(keep[f], rule ? 1 : 0) << "drop_q31 " << drop_q31 << " feature " << f;
      ASSERT_EQ(DropoutKeeps(drop_q31, 11, 5, 3, f, kFeatures), rule) << "drop_q31 " << drop_q31 << " feature " << f;
    }
  }
}

TEST(QuantFixedPoint, RoundingRules) {
  EXPECT_EQ(RoundShift<int64_t>(5, 1), 3);    // 2.5 -> 3
  EXPECT_EQ(RoundShift<int64_t>(-5, 1), -2);  // -2.5 -> -2 (ties toward +inf)
  EXPECT_EQ(RoundShift<int64_t>(-7, 2), -2);  // -1.75 -> -2
  EXPECT_EQ(RoundShift<int64_t>(3, -2), 12);
  EXPECT_EQ(DivRound(5, 2), 3);
  EXPECT_EQ(DivRound(-5, 2), -3);  // ties away from zero
  EXPECT_EQ(DivRound(7, -2), -4);
  EXPECT_EQ(DivRound(-6, 4), -2);
}

// DivRound's 64-bit path and DivRound64 against the rounding rule done in 128 bits (n / d
// to nearest, ties away from zero), at magnitudes on both sides of 2^62.
TEST(QuantFixedPoint, DivisionShortcutsRoundAsThe128BitRule) {
  auto rule = [](int128 n, int128 d) {
    if (d < 0) {
      n = -n;
      d = -d;
    }
    const int128 q = (n < 0 ? -n : n) / d, r = (n < 0 ? -n : n) % d;
    const int128 rounded = 2 * r >= d ? q + 1 : q;
    return n < 0 ? -rounded : rounded;
  };
  std::mt19937_64 rng(41);
  for (int k = 0; k < 20000; ++k) {
    const int n_bits = UniformInt(rng, 1, 64), d_bits = UniformInt(rng, 1, 63);
    const int64_t n = static_cast<int64_t>(rng() >> (64 - n_bits)) * (rng() % 2 == 0 ? 1 : -1);
    int64_t d = static_cast<int64_t>(rng() >> (64 - d_bits));
    if (d == 0) d = 1;
    if (k % 3 == 0) d = -d;
    ASSERT_EQ(DivRound(n, d), rule(n, d)) << n << " / " << d;
    const int128 wide = (int128{n} << 40) + static_cast<int128>(rng() % 1000);
    ASSERT_EQ(DivRound(wide, d), rule(wide, d));
    const int64_t n62 = n / 4, d62 = (d < 0 ? -d : d) / 4 + 1;  // |n| < 2^62, 0 < d < 2^62
    ASSERT_EQ(DivRound64(n62, d62), rule(n62, d62)) << n62 << " / " << d62;
  }
}

// MovingAverageQ30 against Adam's moment update as first written, in 128 bits, over
// the ranges Adam gives it (m and x below 2^47 in magnitude; v and g^2 in [0, 2^62]),
// with its two betas and ones at the ends of (0, 2^30).
TEST(QuantFixedPoint, MovingAverageIsTheQ30RuleIn64Bits) {
  auto rule = [](int64_t m, int64_t x, int64_t c) {
    const int128 b = (int128{1} << 30) - c;
    return static_cast<int64_t>(RoundShift<int128>(b * m + int128{c} * x, 30));
  };
  std::mt19937_64 rng(43);
  const int64_t rates[] = {107374182, 1073742, 1, (int64_t{1} << 30) - 1};  // 2^30 - beta1, 2^30 - beta2, ends
  for (int k = 0; k < 40000; ++k) {
    const int64_t c = rates[k % 4];
    const int bits = UniformInt(rng, 1, 47);
    const int64_t m = static_cast<int64_t>(rng() >> (64 - bits)) * (rng() % 2 == 0 ? 1 : -1);
    const int64_t x = static_cast<int64_t>(rng() >> (64 - UniformInt(rng, 1, 47))) * (rng() % 2 == 0 ? 1 : -1);
    ASSERT_EQ(MovingAverageQ30(m, x, c), rule(m, x, c)) << m << " " << x << " " << c;
    const int64_t v = static_cast<int64_t>(rng() >> 2), g2 = static_cast<int64_t>(rng() >> UniformInt(rng, 2, 63));
    ASSERT_EQ(MovingAverageQ30(v, g2, c), rule(v, g2, c)) << v << " " << g2 << " " << c;
  }
  EXPECT_EQ(MovingAverageQ30(0, int64_t{1} << 62, 1073742), rule(0, int64_t{1} << 62, 1073742));
  EXPECT_EQ(MovingAverageQ30(int64_t{1} << 62, 0, 1073742), rule(int64_t{1} << 62, 0, 1073742));
  EXPECT_EQ(MovingAverageQ30(-5, 5, int64_t{1} << 29), 0);  // half way: -5 + RoundShift(5 2^30, 30)
}

TEST(QuantFixedPoint, IntegerSquareRootIsTheFloor) {
  std::mt19937_64 rng(5);
  for (uint64_t v = 0; v < 2000; ++v) {
    const uint64_t r = ISqrt(v);
    EXPECT_LE(r * r, v);
    EXPECT_GT((r + 1) * (r + 1), v);
  }
  for (int k = 0; k < 2000; ++k) {
    const uint128 v = (uint128{rng()} << 60) | rng();
    const uint128 r = ISqrt(v);
    EXPECT_LE(r * r, v);
    EXPECT_GT((r + 1) * (r + 1), v);
  }
  // Around perfect squares of every size, where a root off by one shows, up to the
  // largest 128-bit value (root 2^64 - 1).
  for (int k = 0; k < 4000; ++k) {
    const uint64_t root = rng() >> (k % 64);
    const uint128 square = uint128{root} * root;
    EXPECT_EQ(ISqrt(square), root);
    if (square > 0) {
      EXPECT_EQ(ISqrt(square - 1), root - 1);
    }
    if (root != UINT64_MAX) {
      EXPECT_EQ(ISqrt(square + 2 * uint128{root}), root);  // (r + 1)^2 - 1
    }
  }
  EXPECT_EQ(ISqrt(~uint128{0}), UINT64_MAX);
  EXPECT_EQ(ISqrt(uint128{1} << 64), uint64_t{1} << 32);
}

// Each level's batch of square roots against ISqrt, on values of every size, around
// perfect squares, and on counts that leave every tail.
TEST(QuantFixedPoint, SquareRootsGiveISqrtAtEveryLevel) {
  struct Level {
    Isa isa;
    void (*roots)(const uint64_t*, int64_t, uint64_t*);
  };
  const Level levels[] = {
      {Isa::kPortable, SquareRootsPortable}, {Isa::kAvx2, SquareRootsAvx2}, {Isa::kAvx512, SquareRootsAvx512}};
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(43);
    for (int trial = 0; trial < 100; ++trial) {
      const int64_t n = UniformInt(rng, 0, 70);
      std::vector<uint64_t> v(n), root(n + 1, 12345);
      for (auto& x : v) {
        x = rng() >> UniformInt(rng, 0, 63);
        if (rng() % 3 == 0) {  // a perfect square, or one below it
          const uint64_t r = x >> 32;
          x = r * r - (rng() % 2 == 0 && r > 0 ? 1 : 0);
        }
      }
      if (n > 0) v[0] = UINT64_MAX;
      level.roots(v.data(), n, root.data());
      for (int64_t i = 0; i < n; ++i) ASSERT_EQ(root[i], ISqrt(v[i])) << IsaName(level.isa) << ", value " << v[i];
      ASSERT_EQ(root[n], 12345u) << "written past the end";
    }
  }
}

// Each level's Adam moments against the rules they are written from (RoundShift,
// Saturate, MovingAverageQ30), on gradients that saturate and ones that do not, shifts
// both ways, v on both sides of the square root's shifted range, and every tail.
TEST(QuantFixedPoint, AdamMomentsFollowTheirRulesAtEveryLevel) {
  struct Level {
    Isa isa;
    void (*moments)(const int64_t*, int64_t, int, int64_t, int64_t, int, int64_t*, int64_t*, uint64_t*);
  };
  const Level levels[] = {
      {Isa::kPortable, AdamMomentsPortable}, {Isa::kAvx2, AdamMomentsAvx2}, {Isa::kAvx512, AdamMomentsAvx512}};
  constexpr int64_t kC1 = 107374182, kC2 = 1073742, kLimit = int64_t{1} << 31;  // 2^30 - Adam's betas
  for (const Level& level : LevelsThisCpuRuns(levels)) {
    std::mt19937_64 rng(47);
    for (int trial = 0; trial < 200; ++trial) {
      const int64_t n = UniformInt(rng, 0, 70);
      const int shift = UniformInt(rng, -8, 12);
      std::vector<int64_t> g(n), m(n), v(n);
      for (int64_t i = 0; i < n; ++i) {
        g[i] = static_cast<int64_t>(rng() >> UniformInt(rng, 24, 63)) * (rng() % 2 == 0 ? 1 : -1);
        m[i] = static_cast<int64_t>(rng() >> UniformInt(rng, 17, 63)) * (rng() % 2 == 0 ? 1 : -1);
        v[i] = static_cast<int64_t>(rng() >> UniformInt(rng, 2, 63));
      }
      std::vector<int64_t> m_out = m, v_out = v;
      std::vector<uint64_t> root_input(n + 1, 12345);
      level.moments(g.data(), n, shift, kC1, kC2, 16, m_out.data(), v_out.data(), root_input.data());
      for (int64_t i = 0; i < n; ++i) {
        const int64_t gi = Saturate<int64_t>(RoundShift<int64_t>(g[i], shift), -kLimit, kLimit);
        ASSERT_EQ(m_out[i], MovingAverageQ30(m[i], gi * 65536, kC1)) << IsaName(level.isa) << " m " << i;
        const int64_t v_rule = MovingAverageQ30(v[i], gi * gi, kC2);
        ASSERT_EQ(v_out[i], v_rule) << IsaName(level.isa) << " v " << i;
        const uint64_t u = static_cast<uint64_t>(v_rule);
        ASSERT_EQ(root_input[i], u < (uint64_t{1} << 46) ? u << 16 : u) << IsaName(level.isa) << " root input " << i;
      }
      ASSERT_EQ(root_input[n], 12345u) << "written past the end";
    }
  }
}

TEST(QuantFixedPoint, NormaliseToInt16) {
  std::vector<int64_t> v = {100000, -3, 65535};
  std::vector<int16_t> out(3);
  const int shift = NormaliseToInt16(v, out.data());
  EXPECT_EQ(shift, 2);  // 100000 needs 17 bits
  EXPECT_EQ(out[0], 25000);
  EXPECT_EQ(out[1], -1);  // -0.75 -> -1
  EXPECT_EQ(out[2], 16384);  // 16383.75 -> 16384
  std::vector<int64_t> small = {-32767, 5};
  EXPECT_EQ(NormaliseToInt16(small, out.data()), 0);
  EXPECT_EQ(out[0], -32767);
}

}  // namespace
}  // namespace nanotune::quant
