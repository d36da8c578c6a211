// The quantizer and the integer model file: the integer forward computes what the
// dequantized float model computes (independent float kernels of core/nn, and
// OpenCV's dnn on its ONNX export), quantized inference stays near the float model,
// and the file round-trips and rejects corruption naming the file and the field.
#include <gtest/gtest.h>
#include <zlib.h>

#include <filesystem>
#include <random>

#include <opencv2/dnn.hpp>
#include <unistd.h>

#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/sim/simulator.h"
#include "quant/int_model_file.h"
#include "quant/quantizer.h"
#include "test/quant/random_int_model.h"

namespace nanotune::quant {
namespace {

// Smooth random frames (blobs on a gradient): closer to camera frames than noise.
std::vector<cv::Mat> Frames(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<cv::Mat> frames;
  for (int k = 0; k < n; ++k) {
    cv::Mat f(96, 160, CV_8UC1);
    const int a = static_cast<int>(rng() % 200), b = static_cast<int>(rng() % 50);
    for (int y = 0; y < 96; ++y) {
      for (int x = 0; x < 160; ++x) f.at<uint8_t>(y, x) = static_cast<uint8_t>((a + b * x / 160 + (x * y) % 37) % 256);
    }
    frames.push_back(f);
  }
  return frames;
}

nn::Model ShippedModel() { return nn::ImportOnnx(std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx"); }

nn::Tensor FloatPredict(const nn::Model& model, const std::vector<cv::Mat>& frames) {
  nn::Network network(model);
  nn::Tensor images;
  data::FramesToTensor(frames, &images);
  return network.Predict(images);
}

// Simulated camera frames (core/sim), the shipped model's own domain.
const std::vector<cv::Mat>& SimFrames() {
  static const std::vector<cv::Mat> frames = [] {
    sim::FlightSpec spec;
    spec.duration_s = 8.0;
    spec.seed = 3;
    const data::Flight flight = sim::SimulateFlight(spec);
    std::vector<cv::Mat> out;
    for (const data::Sample& s : flight.samples) out.push_back(s.image);
    return out;
  }();
  return frames;
}

TEST(Quantizer, QuantizedInferenceStaysNearTheFloatModel) {
  const nn::Model model = ShippedModel();
  const std::vector<cv::Mat>& frames = SimFrames();
  ASSERT_GE(frames.size(), 24u);
  const std::vector<cv::Mat> calibration(frames.begin(), frames.begin() + 12);
  const std::vector<cv::Mat> test(frames.begin() + 12, frames.end());
  const IntModel q = Quantize(model, calibration);
  const int n = static_cast<int>(test.size());
  const std::vector<int32_t> ints = PredictQ16(q, FramesToBytes(test), n, 2);
  const nn::Tensor dequantized = FloatPredict(Dequantize(q, model.spec), test);
  const nn::Tensor original = FloatPredict(model, test);
  double int_vs_original = 0, dequantized_vs_original = 0;
  for (int k = 0; k < 4 * n; ++k) {
    int_vs_original += std::abs(ints[k] / 65536.0 - original[k]) / (4 * n);
    dequantized_vs_original += std::abs(dequantized[k] - original[k]) / (4 * n);
  }
  RecordProperty("int_vs_float_mean_abs", std::to_string(int_vs_original));
  // The target is 0.02 on a flight (measured 0.014); on 12 frames of calibration, 0.03.
  EXPECT_LT(int_vs_original, 0.03);
  // int8 weights alone (the dequantized model has no activation rounding): smaller.
  EXPECT_LT(dequantized_vs_original, int_vs_original);
  EXPECT_LT(dequantized_vs_original, 0.01);
}

TEST(Quantizer, DequantizedExportIsReadByOpenCv) {
  const nn::Model model = ShippedModel();
  const nn::Model dequantized = Dequantize(Quantize(model, Frames(8, 3)), model.spec);
  const std::string path = ::testing::TempDir() + "/quant_dequantized_" + std::to_string(::getpid()) + ".onnx";
  nn::ExportOnnx(dequantized, path);
  cv::dnn::Net net = cv::dnn::readNetFromONNX(path);
  const std::vector<cv::Mat> frames = Frames(2, 4);
  nn::Tensor images;
  data::FramesToTensor(frames, &images);
  const int sizes[] = {2, 1, 96, 160};
  cv::Mat blob(4, sizes, CV_32F);
  std::copy(images.data(), images.data() + images.size(), blob.ptr<float>());
  net.setInput(blob, "image");
  const cv::Mat out = net.forward().clone();
  const nn::Tensor ours = FloatPredict(dequantized, frames);
  ASSERT_EQ(out.total(), 8u);
  for (int k = 0; k < 8; ++k) EXPECT_NEAR(out.ptr<float>()[k], ours[k], 1e-3);
  std::filesystem::remove(path);
}

TEST(IntModelFile, RoundTripsBitForBit) {
  const IntModel q = Quantize(ShippedModel(), Frames(4, 5));
  const std::string bytes = SerializeIntModel(q);
  const IntModel back = ParseIntModel(bytes, "m.ntq");
  EXPECT_EQ(SerializeIntModel(back), bytes);
  ASSERT_EQ(back.stages.size(), q.stages.size());
  for (size_t s = 0; s < q.stages.size(); ++s) {
    EXPECT_EQ(back.stages[s].weight, q.stages[s].weight);
    EXPECT_EQ(back.stages[s].multiplier, q.stages[s].multiplier);
    EXPECT_EQ(back.stages[s].out_exp, q.stages[s].out_exp);
  }
  const std::string path = ::testing::TempDir() + "/quant_roundtrip_" + std::to_string(::getpid()) + ".ntq";
  SaveIntModel(q, path, true);
  EXPECT_EQ(SerializeIntModel(LoadIntModel(path)), bytes);
  EXPECT_THROW(SaveIntModel(q, path, false), std::runtime_error);  // exists, no overwrite
  std::filesystem::remove(path);
}

void ExpectError(const std::string& bytes, const std::string& field) {
  try {
    ParseIntModel(bytes, "broken.ntq");
    ADD_FAILURE() << "no error for a file broken at " << field;
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("broken.ntq"), std::string::npos) << message;
    EXPECT_NE(message.find(field), std::string::npos) << message;
  }
}

TEST(IntModelFile, CorruptFilesNameTheFileAndField) {
  const std::string bytes = SerializeIntModel(Quantize(ShippedModel(), Frames(4, 6)));
  std::string bad = bytes;
  bad[0] = 'X';
  ExpectError(bad, "magic");
  bad = bytes;
  bad[4] = 9;
  ExpectError(bad, "version");
  ExpectError(bytes.substr(0, bytes.size() / 2), "truncated");
  bad = bytes;
  bad[bytes.size() - 100] ^= 0x40;  // inside the last stage's parameters
  ExpectError(bad, "checksum");
  // The first stage's out_c (header 4 + 4 + 4 + name + 3 x 4 + 4, then kind and in_c..in_w).
  const size_t name = bytes.size() > 12 ? static_cast<uint8_t>(bytes[8]) : 0;
  bad = bytes;
  bad[8 + 4 + name + 12 + 4 + 4 + 12] = 5;  // out_c 32 -> 5
  ExpectError(bad, "stages[0].weight");

  // Dimensions each in range whose products overflow an int (found by
  // quant_model_file_fuzz), with a valid checksum: refused, not computed with.
  bad = bytes;
  const size_t stage0 = 8 + 4 + name + 12 + 4;  // its kind
  auto put = [&](size_t at, uint32_t v) {
    for (int i = 0; i < 4; ++i) bad[at + i] = static_cast<char>((v >> (8 * i)) & 0xFF);
  };
  put(stage0 + 4, 1u << 20);       // in_c
  put(stage0 + 4 + 24, 1u << 20);  // kernel
  put(bad.size() - 4, static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(bad.data()),
                                                  static_cast<uInt>(bad.size() - 4))));
  ExpectError(bad, "stages[0].");
}

TEST(IntModelCheck, TapsBeyondExactInt32AccumulatorsAreRefused) {
  IntModel model = testing::RandomIntModel(testing::SmallSpec(), 3);
  Stage& fc = model.stages.back();
  ASSERT_EQ(fc.kind, StageKind::kLinear);
  fc.in_c = 65537;  // 65537 x 127 x 255 > 2^31 - 1: an int32 sum could overflow
  try {
    CheckIntModel(model);
    ADD_FAILURE() << "accepted 65537 taps";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("65537 taps per output"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanotune::quant
