// Fuzzes nn::ImportOnnx: any bytes must give a model or a std::exception naming the
// problem, never a crash, a leak or undefined behaviour. An imported model must also
// run one forward pass (its shapes were checked on import).
#include <cstdint>
#include <exception>

#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "test/fuzz/fuzz_file_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const nanotune::fuzz::ScratchFolder folder;
  const std::string path = folder.Write("model.onnx", data, size);
  try {
    nanotune::nn::Network network(nanotune::nn::ImportOnnx(path));
    const nanotune::nn::FeatureShape in = network.spec().input;
    if (in.count() <= 160 * 96 * 3) {  // one frame of at most a few channels: cheap enough
      nanotune::nn::Tensor image(nanotune::nn::Shape{1, in.c, in.h, in.w});
      network.Predict(image);
    }
  } catch (const std::exception&) {
    // A clear error is the expected outcome for most inputs.
  }
  return 0;
}
