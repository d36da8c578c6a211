// `nanotune info [--model FILE.onnx] [--json]`: the layers of a network with their
// output shapes, parameter counts and forward MACs, all computed from the layer shapes;
// and the CPU level the kernels run at (NANOTUNE_ISA forces a lower one).
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/data_dir.h"
#include "core/nn/model_spec.h"
#include "core/nn/onnx_io.h"
#include "core/util/cpu_isa.h"

namespace nanotune::apps {
namespace {

struct InfoOptions {
  std::string model_path;
  bool json = false;
};

nlohmann::json ShapeJson(const nn::FeatureShape& shape) { return {shape.c, shape.h, shape.w}; }

nlohmann::json SpecJson(const nn::ModelSpec& spec, const std::string& source) {
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& layer : spec.layers) {
    layers.push_back({{"name", layer.name},
                      {"kind", std::string(nn::ToString(layer.kind))},
                      {"output", ShapeJson(layer.output)},
                      {"parameters", layer.ParameterCount()},
                      {"forward_macs", layer.ForwardMacs()}});
  }
  return {{"model", spec.name},          {"source", source},
          {"input", ShapeJson(spec.input)}, {"output", ShapeJson(spec.output())},
          {"parameters", spec.ParameterCount()}, {"forward_macs", spec.ForwardMacs()},
          {"layers", layers},
          {"isa", std::string(IsaName(ActiveIsa()))},
          {"detected_isa", std::string(IsaName(DetectedIsa()))}};
}

// 14138880 -> "14,138,880"
std::string WithThousands(int64_t value) {
  std::string digits = std::to_string(value);
  for (int i = static_cast<int>(digits.size()) - 3; i > (value < 0 ? 1 : 0); i -= 3) digits.insert(i, ",");
  return digits;
}

void PrintTable(const nn::ModelSpec& spec, const std::string& source) {
  std::cout << "model " << spec.name << " (" << source << "), input " << spec.input.ToString() << "\n";
  char line[160];
  std::snprintf(line, sizeof(line), "%-14s %-12s %-10s %12s %14s\n", "layer", "kind", "output", "parameters",
                "forward MACs");
  std::cout << line;
  for (const auto& layer : spec.layers) {
    std::snprintf(line, sizeof(line), "%-14s %-12s %-10s %12s %14s\n", layer.name.c_str(),
                  std::string(nn::ToString(layer.kind)).c_str(), layer.output.ToString().c_str(),
                  WithThousands(layer.ParameterCount()).c_str(), WithThousands(layer.ForwardMacs()).c_str());
    std::cout << line;
  }
  std::cout << "parameters: " << WithThousands(spec.ParameterCount()) << "\n"
            << "forward_macs: " << WithThousands(spec.ForwardMacs()) << " per frame\n"
            << "isa: " << IsaName(ActiveIsa()) << " (this CPU has " << IsaName(DetectedIsa())
            << "; NANOTUNE_ISA=avx512|avx2|portable forces a lower level)\n";
}

CommandRunner SetupInfo(CLI::App& app) {
  auto options = std::make_shared<InfoOptions>();
  app.add_option("--model", options->model_path, "ONNX file to describe (default: the built-in Frontnet 160x32)");
  app.add_flag("--json", options->json, "Print one JSON object instead of a table");
  return [options]() {
    nn::ModelSpec spec;
    std::string source;
    if (options->model_path.empty()) {
      spec = nn::FrontnetSpec();
      source = "built-in FrontnetSpec(), no --model given";
    } else {
      spec = nn::ImportOnnx(options->model_path).spec;  // errors reach main(), which exits 1
      source = options->model_path;
    }
    // Where this executable looks for what it ships with (installed or build tree).
    const std::string data_dir = DataDir().string();
    const bool shipped_model = std::filesystem::is_regular_file(ShippedModelPath());
    if (options->json) {
      nlohmann::json out = SpecJson(spec, source);
      out["data_dir"] = data_dir;
      out["shipped_model"] = shipped_model ? ShippedModelPath().string() : "";
      std::cout << DumpJson(out) << "\n";
    } else {
      PrintTable(spec, source);
      std::cout << "data: " << data_dir << " (shipped model "
                << (shipped_model ? ShippedModelPath().string() : std::string("missing")) << ")\n";
    }
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("info", "Print a model's layers, output shapes, parameters and forward MACs",
                          SetupInfo);

}  // namespace
}  // namespace nanotune::apps
