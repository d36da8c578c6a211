#include "core/nn/internal/activation.h"

#include <algorithm>
#include <cstring>

#include "core/nn/internal/parallel.h"

namespace nanotune::nn {

void ToChannelMajor(const Tensor& nchw, BatchActivation* out, int threads) {
  const Shape s = nchw.shape();
  out->Resize(s.n, {s.c, s.h, s.w});
  const int64_t pixels = int64_t{s.h} * s.w;
  ParallelFor(s.n, threads, [&](int64_t n) {
    for (int c = 0; c < s.c; ++c) {
      std::memcpy(out->channel(c) + n * pixels, nchw.data() + (n * s.c + c) * pixels, pixels * sizeof(float));
    }
  });
}

Tensor FromChannelMajor(const BatchActivation& activation) {
  const FeatureShape f = activation.shape();
  Tensor out(Shape{activation.batch(), f.c, f.h, f.w});
  const int64_t pixels = activation.pixels();
  for (int c = 0; c < f.c; ++c) {
    for (int n = 0; n < activation.batch(); ++n) {
      std::memcpy(out.data() + (int64_t{n} * f.c + c) * pixels, activation.channel(c) + n * pixels,
                  pixels * sizeof(float));
    }
  }
  return out;
}

}  // namespace nanotune::nn
