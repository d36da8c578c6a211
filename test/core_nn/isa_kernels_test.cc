// Each CPU level's kernel table (core/nn/internal/kernel_table.h), called directly,
// against plain scalar references written here: the stride-2 gather/scatter, the
// ReLU masks, the 2x2 max-pool and its backward, the transpose and the GEMM. Integer
// and data-movement results must be the same bits at every level; the GEMM within
// the float rounding bound of a double reference.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "core/nn/internal/kernel_table.h"
#include "core/util/cpu_isa.h"
#include "test/core_nn/test_util.h"

namespace nanotune::nn {
namespace {

std::vector<float> Random(int64_t n, uint64_t seed) {
  const auto v = test_ref::RandomVector(n, seed);
  return {v.begin(), v.end()};
}

std::vector<const KernelTable*> Tables() {
  std::vector<const KernelTable*> tables;
  for (Isa isa : test_ref::AvailableIsas()) tables.push_back(KernelsFor(isa));
  return tables;
}

TEST(IsaKernelsTest, EveryLevelUpToTheDetectedOneHasItsTable) {
  for (Isa isa : {Isa::kPortable, Isa::kAvx2, Isa::kAvx512}) {
    const KernelTable* table = KernelsFor(isa);
    if (static_cast<int>(isa) <= static_cast<int>(DetectedIsa())) {
      ASSERT_NE(table, nullptr) << IsaName(isa);
      EXPECT_EQ(table->isa, isa);
      // Every kernel is filled in (the pool kernels exactly when there is a vector path).
      EXPECT_TRUE(table->blocks_for && table->max_tile_units && table->tile_kernel && table->transpose &&
                  table->gather_even && table->scatter_add_even && table->pack_positive && table->apply_mask &&
                  table->gemm && table->sum && table->sum_squared_deviations && table->sum_product_deviations &&
                  table->affine && table->batch_norm_input_grad && table->scale && table->add)
          << IsaName(isa);
      EXPECT_EQ(table->max_pool_2x2 != nullptr, table->pool_vector > 0);
      EXPECT_EQ(table->affine_max_pool_2x2 != nullptr, table->pool_vector > 0);
      EXPECT_EQ(table->affine_max_pool_2x2 != nullptr, table->pool_vector > 0);
      EXPECT_EQ(table->wgrad_blocks_for != nullptr && table->wgrad_kernel != nullptr, table->wgrad_channels > 0);
      EXPECT_EQ(table->lane_wgrad_kernel != nullptr && table->lane_wgrad_taps >= 1 &&
                    table->lane_wgrad_taps <= kMaxPixelLaneTaps,
                table->lane_wgrad_channels > 0);
      EXPECT_EQ(table->lane_conv_kernel != nullptr && table->lane_conv_vectors >= 1, table->lane_conv_channels > 0);
      EXPECT_EQ(table->max_pool_2x2_backward != nullptr, table->pool_vector > 0);
    } else {
      EXPECT_EQ(table, nullptr) << IsaName(isa);
    }
  }
  EXPECT_EQ(Kernels().isa, ActiveIsa());
  const char* forced = std::getenv("NANOTUNE_ISA");
  if (forced != nullptr && *forced != '\0') {
    EXPECT_EQ(IsaName(ActiveIsa()), forced);
  }
}

TEST(IsaKernelsTest, StrideTwoGatherAndScatterMatchScalarLoops) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    for (int count = 0; count <= 70; ++count) {
      const std::vector<float> src = Random(2 * count + 1, count);
      std::vector<float> dst(count + 3, -7.0f);
      k->gather_even(src.data(), count, dst.data());
      for (int i = 0; i < count; ++i) ASSERT_EQ(dst[i], src[2 * i]) << count << " " << i;
      for (int i = count; i < count + 3; ++i) ASSERT_EQ(dst[i], -7.0f) << "wrote past the row";

      const std::vector<float> add = Random(count, count + 100);
      std::vector<float> row = Random(2 * count + 1, count + 200);
      const std::vector<float> before = row;
      k->scatter_add_even(add.data(), count, row.data());
      for (int i = 0; i < 2 * count + 1; ++i) {
        const float expected = i % 2 == 0 && i / 2 < count ? before[i] + add[i / 2] : before[i];
        ASSERT_EQ(row[i], expected) << count << " " << i;
      }
    }
  }
}

TEST(IsaKernelsTest, ReluMasksMatchComparisonsBitForBit) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    for (int64_t count : {1, 63, 64, 65, 128, 200}) {
      std::vector<float> values = Random(count, count);
      values[0] = 0.0f;
      if (count > 2) values[2] = -0.0f;
      if (count > 5) values[5] = std::numeric_limits<float>::quiet_NaN();
      std::vector<uint64_t> mask((count + 63) / 64, ~uint64_t{0});
      k->pack_positive(values.data(), count, mask.data());
      for (int64_t i = 0; i < count; ++i) {
        ASSERT_EQ((mask[i / 64] >> (i % 64)) & 1, values[i] > 0.0f ? 1u : 0u) << count << " " << i;
      }
      for (int64_t i = count; i < static_cast<int64_t>(mask.size()) * 64; ++i) {
        ASSERT_EQ((mask[i / 64] >> (i % 64)) & 1, 0u) << "bits past the data must be zero";
      }
      const std::vector<float> in = Random(count, count + 1);
      std::vector<float> out(count);
      k->apply_mask(mask.data(), in.data(), 2.5f, count, out.data());
      for (int64_t i = 0; i < count; ++i) {
        const float expected = values[i] > 0.0f ? in[i] * 2.5f : 0.0f;
        ASSERT_EQ(out[i], expected) << count << " " << i;
        ASSERT_FALSE(std::signbit(out[i]) && !(values[i] > 0.0f)) << "a masked value is +0";
      }
    }
  }
}

// Rows of whole code words and rows that end inside one, in buffers of exactly the
// row's values (the sanitized run catches a read or write past them).
constexpr int kPoolRowLengths[] = {7, 32, 40};

uint32_t CodeAt(const std::vector<uint32_t>& codes, int o) { return (codes[o / 16] >> (2 * (o % 16))) & 3; }

// Two input rows of 2 * outputs values step * k + offset (k < 5): a small set, so that
// windows have ties.
std::pair<std::vector<float>, std::vector<float>> TiedRows(int outputs, float step, float offset) {
  std::vector<float> r0(2 * outputs), r1(2 * outputs);
  for (int i = 0; i < 2 * outputs; ++i) {
    r0[i] = step * static_cast<float>((i * 7 + 3) % 5) + offset;
    r1[i] = step * static_cast<float>((i * 11 + 1) % 5) + offset;
  }
  return {r0, r1};
}

// Codes past a row's last output are zero.
void ExpectNoCodesPastTheRow(const std::vector<uint32_t>& codes, int outputs) {
  if (outputs % 16 != 0) {
    EXPECT_EQ(codes.back() >> (2 * (outputs % 16)), 0u) << "codes past the row";
  }
}

TEST(IsaKernelsTest, MaxPoolRowsTakeTheFirstMaximumAndRouteGradientsBack) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    if (k->pool_vector == 0) continue;  // the portable level pools in pool_rows.cc's loops
    for (const int outputs : kPoolRowLengths) {
      SCOPED_TRACE(outputs);
      // Ties: the first maximum wins.
      const auto [r0, r1] = TiedRows(outputs, 1.0f, -2.0f);
      std::vector<float> out(outputs);
      std::vector<uint32_t> codes((outputs + 15) / 16);
      k->max_pool_2x2(r0.data(), r1.data(), outputs, out.data(), codes.data());
      for (int o = 0; o < outputs; ++o) {
        const float window[4] = {r0[2 * o], r0[2 * o + 1], r1[2 * o], r1[2 * o + 1]};
        int best = 0;
        for (int j = 1; j < 4; ++j) best = window[j] > window[best] ? j : best;
        ASSERT_EQ(out[o], window[best]) << o;
        ASSERT_EQ(CodeAt(codes, o), static_cast<uint32_t>(best)) << o;
      }
      ExpectNoCodesPastTheRow(codes, outputs);
      const std::vector<float> g = Random(outputs, 3);
      std::vector<float> d0(2 * outputs, 9.0f), d1(2 * outputs, 9.0f);
      k->max_pool_2x2_backward(codes.data(), g.data(), outputs, d0.data(), d1.data());
      for (int o = 0; o < outputs; ++o) {
        const int best = static_cast<int>(CodeAt(codes, o));
        const float got[4] = {d0[2 * o], d0[2 * o + 1], d1[2 * o], d1[2 * o + 1]};
        for (int j = 0; j < 4; ++j) ASSERT_EQ(got[j], j == best ? g[o] : 0.0f) << o << " " << j;
      }
    }
  }
}

TEST(IsaKernelsTest, AffineMaxPoolRowsPoolTheNormalisedValuesAndKeepTheInputAtTheMaximum) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    if (k->pool_vector == 0) continue;  // the portable level pools in pool_rows.cc's loops
    for (const int outputs : kPoolRowLengths) {
      SCOPED_TRACE(outputs);
      // With ties; a negative scale makes the smallest input the maximum.
      const auto [r0, r1] = TiedRows(outputs, 0.37f, -0.9f);
      for (const float scale : {1.7f, -0.6f}) {
        const float shift = 0.25f;
        std::vector<float> out(outputs), x_at_max(outputs);
        std::vector<uint32_t> codes((outputs + 15) / 16);
        k->affine_max_pool_2x2(r0.data(), r1.data(), scale, shift, outputs, out.data(), x_at_max.data(),
                               codes.data());
        for (int o = 0; o < outputs; ++o) {
          const float x[4] = {r0[2 * o], r0[2 * o + 1], r1[2 * o], r1[2 * o + 1]};
          float v[4];
          for (int j = 0; j < 4; ++j) v[j] = std::fma(x[j], scale, shift);
          int best = 0;
          for (int j = 1; j < 4; ++j) best = v[j] > v[best] ? j : best;
          ASSERT_EQ(out[o], v[best]) << scale << " " << o;
          ASSERT_EQ(x_at_max[o], x[best]) << scale << " " << o;
          ASSERT_EQ(CodeAt(codes, o), static_cast<uint32_t>(best)) << scale << " " << o;
        }
        ExpectNoCodesPastTheRow(codes, outputs);
      }
    }
  }
}

TEST(IsaKernelsTest, TransposeMovesEveryValue) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    for (int rows : {1, 3, 8, 16, 17, 40}) {
      for (int cols : {1, 5, 8, 16, 33}) {
        const int64_t src_stride = cols + 2, dst_stride = rows + 3;
        const std::vector<float> src = Random(rows * src_stride, rows * 100 + cols);
        std::vector<float> dst(cols * dst_stride, -5.0f);
        k->transpose(src.data(), src_stride, rows, cols, dst.data(), dst_stride);
        for (int j = 0; j < cols; ++j) {
          for (int64_t i = 0; i < dst_stride; ++i) {
            const float expected = i < rows ? src[i * src_stride + j] : -5.0f;
            ASSERT_EQ(dst[j * dst_stride + i], expected) << rows << "x" << cols << " " << i << "," << j;
          }
        }
      }
    }
  }
}

// The weight gradient's tile: sums over rows of pixels with their own offsets and
// steps, R channels of which `channels` are written, against a double reference; the
// same bits at every level (one fused multiply-add per pixel, in pixel order).
TEST(IsaKernelsTest, WeightGradientTilesSumTheirPixelsInOrderAtEveryLevel) {
  const int rows = 3, row_pixels = 5, x_step = 40, dy_step = 11;
  const std::vector<int64_t> x_rows = {0, 250, 530}, dy_rows = {0, 70, 150};
  const std::vector<float> x = Random(800, 3), dy = Random(240, 4);
  std::vector<float> first;
  for (const KernelTable* table : Tables()) {
    if (table->wgrad_channels == 0) continue;
    SCOPED_TRACE(IsaName(table->isa));
    const int r_max = table->wgrad_channels;
    ASSERT_LE(r_max, 16);
    for (int row_vectors : {1, 2, 3, 6}) {
      const int blocks = table->wgrad_blocks_for(row_vectors);
      ASSERT_EQ(row_vectors % blocks, 0);
      const WeightGradKernel kernel = table->wgrad_kernel(blocks);
      ASSERT_NE(kernel, nullptr);
      const int taps = 16 * blocks, out_stride = taps + 7;
      for (int channels : {r_max, r_max - 3}) {
        std::vector<float> out(r_max * out_stride, 42.0f);
        kernel({x.data(), x_rows.data(), x_step, dy.data(), dy_rows.data(), dy_step, rows, row_pixels, out.data(),
                out_stride, channels});
        for (int r = 0; r < r_max; ++r) {
          for (int t = 0; t < out_stride; ++t) {
            if (r >= channels || t >= taps) {
              ASSERT_EQ(out[r * out_stride + t], 42.0f) << "wrote outside the tile: " << r << "," << t;
              continue;
            }
            double exact = 0.0, bound = 0.0;
            for (int row = 0; row < rows; ++row) {
              for (int p = 0; p < row_pixels; ++p) {
                const double term = double{x[x_rows[row] + p * x_step + t]} * dy[dy_rows[row] + p * dy_step + r];
                exact += term;
                bound += std::abs(term);
              }
            }
            ASSERT_NEAR(out[r * out_stride + t], exact, rows * row_pixels * 0x1.0p-24 * bound) << r << "," << t;
          }
        }
        if (blocks == 1 && channels == r_max) {
          // Rows every level writes: the first min(R) channels of one block.
          std::vector<float> head;
          for (int r = 0; r < 4; ++r) {
            head.insert(head.end(), out.begin() + r * out_stride, out.begin() + r * out_stride + 16);
          }
          if (first.empty()) {
            first = head;
          } else {
            EXPECT_EQ(head, first) << "another level summed in another order";
          }
        }
      }
    }
  }
}

TEST(IsaKernelsTest, PixelLaneWeightGradientSumsEachLaneInOrderAtEveryLevel) {
  // Rows of 32 pixels (two vectors); tap offsets as the split rows of conv2d.cc give
  // them, one of them in the second half of the row.
  const int rows = 3, row_pixels = 32;
  const std::vector<int64_t> tap_offsets = {0, 41, 1, 42, 2};
  const std::vector<float> x = Random(3 * 90, 5), dy = Random(4 * 100 + 3 * 33, 6);
  const std::vector<const float*> x_rows = {x.data(), x.data() + 90, x.data() + 180};
  const int64_t dy_channel = 100;
  const std::vector<const float*> dy_rows = {dy.data(), dy.data() + 33, dy.data() + 66};
  for (const KernelTable* table : Tables()) {
    if (table->lane_wgrad_channels == 0) continue;
    SCOPED_TRACE(IsaName(table->isa));
    for (int channels = 1; channels <= table->lane_wgrad_channels; ++channels) {
      for (int taps = 1; taps <= table->lane_wgrad_taps; ++taps) {
        const PixelLaneWeightGradKernel kernel = table->lane_wgrad_kernel(channels, taps);
        ASSERT_NE(kernel, nullptr) << channels << "x" << taps;
        std::vector<float> out(channels * taps * 16 + 16, 42.0f);
        kernel({x_rows.data(), tap_offsets.data(), dy_rows.data(), dy_channel, rows, row_pixels, out.data()});
        for (int i = channels * taps * 16; i < static_cast<int>(out.size()); ++i) {
          ASSERT_EQ(out[i], 42.0f) << "wrote past the tile";
        }
        for (int c = 0; c < channels; ++c) {
          for (int t = 0; t < taps; ++t) {
            for (int lane = 0; lane < 16; ++lane) {
              // Lane l sums pixels l and l + 16 of every row, row by row, in order.
              float sum = 0.0f;
              for (int r = 0; r < rows; ++r) {
                for (int p = lane; p < row_pixels; p += 16) {
                  sum = std::fma(x_rows[r][tap_offsets[t] + p], dy_rows[r][c * dy_channel + p], sum);
                }
              }
              ASSERT_EQ(out[(c * taps + t) * 16 + lane], sum) << c << "," << t << "," << lane;
            }
          }
        }
      }
    }
  }
}

TEST(IsaKernelsTest, PixelLaneConvSumsTheTapsInOrderThenScalesShiftsAndClamps) {
  // A 3x3 kernel over three split rows; tile outputs channels 100 floats apart.
  const int k = 3;
  const std::vector<int64_t> tap_offsets = {0, 90, 1};
  const std::vector<float> x = Random(3 * 200, 7), weights = Random(4 * k * k, 8);
  const std::vector<float> scale = Random(4, 9), shift = Random(4, 10);
  const std::vector<const float*> rows = {x.data(), x.data() + 200, x.data() + 400};
  const int64_t out_channel = 100;
  for (const KernelTable* table : Tables()) {
    if (table->lane_conv_channels == 0) continue;
    SCOPED_TRACE(IsaName(table->isa));
    for (bool relu : {false, true}) {
      for (int channels = 1; channels <= table->lane_conv_channels; ++channels) {
        for (int vectors = 1; vectors <= table->lane_conv_vectors; ++vectors) {
          const PixelLaneConvKernel kernel = table->lane_conv_kernel(channels, vectors);
          ASSERT_NE(kernel, nullptr) << channels << "x" << vectors;
          std::vector<float> out(4 * out_channel, 42.0f);
          kernel({rows.data(), tap_offsets.data(), k, weights.data(), scale.data(), shift.data(), relu, out.data(),
                  out_channel});
          for (int c = 0; c < 4; ++c) {
            for (int p = 0; p < out_channel; ++p) {
              if (c >= channels || p >= 16 * vectors) {
                ASSERT_EQ(out[c * out_channel + p], 42.0f) << "wrote outside the tile: " << c << "," << p;
                continue;
              }
              float sum = 0.0f;
              for (int kh = 0; kh < k; ++kh) {
                for (int kw = 0; kw < k; ++kw) {
                  sum = std::fma(rows[kh][tap_offsets[kw] + p], weights[(c * k + kh) * k + kw], sum);
                }
              }
              float y = std::fma(sum, scale[c], shift[c]);
              if (relu) y = std::max(0.0f, y);
              ASSERT_EQ(out[c * out_channel + p], y) << c << "," << p;
            }
          }
        }
      }
    }
  }
}

TEST(IsaKernelsTest, GemmMatchesADoubleProductInEveryTransposition) {
  const int m = 19, n = 37, k = 70;
  for (const KernelTable* table : Tables()) {
    SCOPED_TRACE(IsaName(table->isa));
    for (bool ta : {false, true}) {
      for (bool tb : {false, true}) {
        // Leading dimensions wider than the rows: the strided views of the conv layers.
        const int64_t lda = (ta ? m : k) + 3, ldb = (tb ? k : n) + 1, ldc = n + 5;
        const std::vector<float> a = Random((ta ? k : m) * lda, 1), b = Random((tb ? n : k) * ldb, 2);
        std::vector<float> c(m * ldc, 42.0f);
        table->gemm({m, n, k, a.data(), lda, ta, b.data(), ldb, tb, c.data(), ldc});
        for (int i = 0; i < m; ++i) {
          for (int j = 0; j < ldc; ++j) {
            if (j >= n) {
              ASSERT_EQ(c[i * ldc + j], 42.0f) << "wrote past the row";
              continue;
            }
            double exact = 0.0, bound = 0.0;
            for (int p = 0; p < k; ++p) {
              const double term = double{ta ? a[p * lda + i] : a[i * lda + p]} * (tb ? b[j * ldb + p] : b[p * ldb + j]);
              exact += term;
              bound += std::abs(term);
            }
            ASSERT_NEAR(c[i * ldc + j], exact, k * 0x1.0p-24 * bound) << ta << tb << " " << i << "," << j;
          }
        }
      }
    }
  }
}

TEST(IsaKernelsTest, ChannelReductionsAndBatchNormLoopsMatchDoubleArithmetic) {
  for (const KernelTable* k : Tables()) {
    SCOPED_TRACE(IsaName(k->isa));
    for (int64_t n : {1, 7, 512, 513, 3000}) {
      const std::vector<float> x = Random(n, n), g = Random(n, n + 1);
      const float c = 0.25f;
      double sum = 0.0, sq = 0.0, prod = 0.0, bound = 0.0;
      for (int64_t i = 0; i < n; ++i) {
        sum += x[i];
        sq += (double{x[i]} - c) * (double{x[i]} - c);
        prod += double{g[i]} * (double{x[i]} - c);
        bound += 2.0;  // |x|, |g| <= 1 and |x - c| <= 1.25: every term and partial sum is small
      }
      // Float sums over blocks of kReductionBlock values: within block * 2^-24 * sum |terms|.
      const double tol = kReductionBlock * 0x1.0p-24 * bound;
      EXPECT_NEAR(k->sum(x.data(), n), sum, tol) << n;
      EXPECT_NEAR(k->sum_squared_deviations(x.data(), c, n), sq, 2 * tol) << n;
      EXPECT_NEAR(k->sum_product_deviations(g.data(), x.data(), c, n), prod, 2 * tol) << n;

      std::vector<float> y(n), added = g;
      for (bool relu : {false, true}) {
        k->affine(x.data(), 1.5f, -0.2f, relu, n, y.data());
        for (int64_t i = 0; i < n; ++i) {
          const double expected = double{x[i]} * 1.5 - 0.2;
          ASSERT_NEAR(y[i], relu ? std::max(0.0, expected) : expected, 4e-7) << n << " " << i;
        }
      }
      std::vector<float> grad = g;
      k->batch_norm_input_grad({x.data(), n, 0.1f, 2.0f, 0.75f, 0.05f, -0.3f}, grad.data());
      for (int64_t i = 0; i < n; ++i) {
        const double expected = 0.75 * (double{g[i]} - 0.05 - (double{x[i]} - 0.1) * 2.0 * -0.3);
        ASSERT_NEAR(grad[i], expected, 2e-6) << n << " " << i;
      }
      k->add(x.data(), n, added.data());
      for (int64_t i = 0; i < n; ++i) ASSERT_EQ(added[i], g[i] + x[i]) << n << " " << i;
      k->scale(-2.0f, n, added.data());
      for (int64_t i = 0; i < n; ++i) ASSERT_EQ(added[i], (g[i] + x[i]) * -2.0f) << n << " " << i;
    }
  }
}

}  // namespace
}  // namespace nanotune::nn
