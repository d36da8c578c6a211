// `nanotune predict --model FILE.onnx --images DIR --out poses.csv`: the model's
// pose estimate for every PNG frame in a folder.
#include <filesystem>
#include <iostream>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/util/csv.h"
#include "core/train/finetune.h"

namespace nanotune::apps {
namespace {

namespace fs = std::filesystem;

std::string Number(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.9g", value);
  return text;
}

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
  app.add_option("--batch", opt->batch, "Frames per forward pass")->capture_default_str()->check(IntegerIn(1, 4096));
  AddThreadsOption(app, opt->threads);
  app.add_flag("--force", opt->force, "Overwrite --out if it exists");
  return [opt]() {
    // Every frame is read and checked before any output is written.
    const data::FrameFolder folder = data::ReadFrameFolder(opt->images);
    std::vector<std::string> inputs = folder.paths;
    inputs.push_back(opt->model);
    CheckOutputPath(opt->out, opt->force, inputs);
    nn::Network network(nn::ImportOnnx(opt->model));
    network.set_threads(opt->threads);
    const std::vector<geometry::Pose4d> poses = train::PredictImages(network, folder.frames, opt->batch);
    if (const int bad = train::FirstNonFinitePose(poses); bad >= 0) {
      throw std::runtime_error(opt->model + " predicts a non-finite pose for " + folder.paths[bad] +
                               "; nothing was written");
    }
    CsvTable table;
    table.header = {"file", "x", "y", "z", "phi"};
    for (size_t k = 0; k < poses.size(); ++k) {
      const geometry::Pose4d& p = poses[k];
      table.rows.push_back({fs::path(folder.paths[k]).filename().string(), Number(p.x), Number(p.y), Number(p.z),
                            Number(p.phi)});
    }
    WriteCsvAtomically(opt->out, table, opt->force ? Overwrite::kYes : Overwrite::kNo);
    std::cerr << "predict: " << poses.size() << " frames -> " << opt->out << "\n";
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("predict", "Estimate the subject's pose in every PNG frame of a folder", SetupPredict);

}  // namespace
}  // namespace nanotune::apps
