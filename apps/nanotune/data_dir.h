#pragma once
// Where the executable finds what it ships with (the sim-pretrained model, the chip
// files): $NANOTUNE_DATA_DIR when set, else ../share/nanotune beside the executable's
// own folder, which is <prefix>/share/nanotune when installed and <build>/share/nanotune
// in the build tree. Never a path compiled in from the source tree.

#include <filesystem>

namespace nanotune::apps {

std::filesystem::path DataDir();

// DataDir()/models/frontnet_sim.onnx: the default model of demo, experiment and daemon.
std::filesystem::path ShippedModelPath();

// DataDir()/models/frontnet160x32.onnx, the real PULP-Frontnet, when the build found it
// (it is not part of the package); empty when absent.
std::filesystem::path RealFrontnetPath();

}  // namespace nanotune::apps
