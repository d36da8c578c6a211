#include "apps/nanotune/data_dir.h"

#include <cstdlib>
#include <system_error>

namespace nanotune::apps {
namespace fs = std::filesystem;

fs::path DataDir() {
  if (const char* forced = std::getenv("NANOTUNE_DATA_DIR"); forced != nullptr && *forced != '\0') {
    return fs::path(forced);
  }
  std::error_code error;
  const fs::path executable = fs::read_symlink("/proc/self/exe", error);
  if (error) return fs::path("share") / "nanotune";
  return (executable.parent_path().parent_path() / "share" / "nanotune").lexically_normal();
}

fs::path ShippedModelPath() { return DataDir() / "models" / "frontnet_sim.onnx"; }

fs::path RealFrontnetPath() {
  const fs::path path = DataDir() / "models" / "frontnet160x32.onnx";
  std::error_code error;
  return fs::is_regular_file(path, error) ? path : fs::path();
}

}  // namespace nanotune::apps
