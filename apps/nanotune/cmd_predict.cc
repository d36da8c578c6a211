// `nanotune predict --model FILE.onnx --images DIR --out poses.csv`: the model's
// pose estimate for every PNG frame in a folder.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"

namespace nanotune::apps {
namespace {

namespace fs = std::filesystem;

CommandRunner SetupPredict(CLI::App& app) {
  struct Options {
    std::string model, images, out;
    int batch = 32;
    int threads = 2;
    bool force = false;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--model", opt->model, "ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--images", opt->images, "Folder of 160x96 gray-scale PNG frames")->required()->check(CLI::ExistingDirectory);
  app.add_option("--out", opt->out, "CSV to write: file,x,y,z,phi")->required();
  app.add_option("--batch", opt->batch, "Frames per forward pass")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--threads", opt->threads, "Threads")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_flag("--force", opt->force, "Overwrite --out if it exists");
  return [opt]() {
    CheckOutputPath(opt->out, opt->force);
    std::vector<fs::path> files;
    for (const auto& entry : fs::directory_iterator(opt->images)) {
      std::string ext = entry.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
      if (entry.is_regular_file() && ext == ".png") files.push_back(entry.path());
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) throw std::invalid_argument("no PNG files in " + opt->images);
    // Read and check every frame before any output is written.
    std::vector<cv::Mat> frames;
    for (const auto& file : files) frames.push_back(data::ReadFramePng(file.string()));

    nn::Network network(nn::ImportOnnx(opt->model));
    network.set_threads(opt->threads);
    const std::string tmp = opt->out + ".tmp";
    std::ofstream csv(tmp);
    if (!csv) throw std::runtime_error("cannot write " + tmp);
    csv << "file,x,y,z,phi\n";
    csv.precision(9);
    nn::Tensor images;
    for (size_t begin = 0; begin < frames.size(); begin += opt->batch) {
      const size_t end = std::min(frames.size(), begin + opt->batch);
      data::FramesToTensor(std::span<const cv::Mat>(frames.data() + begin, end - begin), &images);
      const nn::Tensor poses = network.Predict(images);
      for (size_t k = begin; k < end; ++k) {
        const float* p = poses.sample(static_cast<int>(k - begin));
        csv << files[k].filename().string() << "," << p[0] << "," << p[1] << "," << p[2] << "," << p[3] << "\n";
      }
    }
    csv.close();
    if (!csv) throw std::runtime_error("writing " + tmp + " failed");
    fs::rename(tmp, opt->out);
    std::cerr << "predict: " << frames.size() << " frames -> " << opt->out << "\n";
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("predict", "Estimate the subject's pose in every PNG frame of a folder", SetupPredict);

}  // namespace
}  // namespace nanotune::apps
