// Loads an ONNX model with the installed nanotune and predicts one frame of constant
// gray: prints the four outputs, one per line.
#include <cstdio>

#include "core/nn/network.h"
#include "core/nn/onnx_io.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: consumer MODEL.onnx\n");
    return 2;
  }
  nanotune::nn::Network network(nanotune::nn::ImportOnnx(argv[1]));
  const nanotune::nn::FeatureShape input = network.spec().input;
  const nanotune::nn::Tensor images({1, input.c, input.h, input.w}, 128.0f);
  const nanotune::nn::Tensor poses = network.Predict(images);
  for (int i = 0; i < poses.shape().c; ++i) std::printf("%.6f\n", poses.sample(0)[i]);
  return 0;
}
