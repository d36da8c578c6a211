#pragma once
// Runs the built `nanotune` executable for end-to-end tests of the command line.

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <sys/wait.h>

namespace nanotune::testing_cli {

inline std::filesystem::path NanotuneBinary() {
  return std::filesystem::path(NANOTUNE_BINARY_DIR) / "apps" / "nanotune";
}

// Runs `nanotune ARGS` with stdout to `stdout_file` and stderr to `stderr_file`;
// returns the exit status (-1 if it did not exit normally).
inline int RunNanotune(const std::string& args, const std::string& stdout_file,
                       const std::string& stderr_file = "/dev/null") {
  // (Built with a stream: GCC 12 warns falsely about "'" + std::string chains.)
  std::ostringstream command;
  command << "'" << NanotuneBinary().string() << "' " << args << " > '" << stdout_file << "' 2> '" << stderr_file
          << "'";
  const int status = std::system(command.str().c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The whole of a file the executable wrote ("" when it is missing).
inline std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream contents;
  contents << in.rdbuf();
  return contents.str();
}

// The real-world Frontnet of ../shared, for the commands that take any model file.
inline const std::string kSharedModel = std::string(NANOTUNE_SHARED_DIR) + "/models/frontnet160x32.onnx";

}  // namespace nanotune::testing_cli
