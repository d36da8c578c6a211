#pragma once
// The project's own Python parts (services/python/nanotune_crazyflie and the generated
// nanotune_msgs bindings), run with the interpreter $NANOTUNE_PYTHON (default python3).
// They are found beside the executable, like its data (data_dir.h): the package under
// DataDir()/python, the bindings in <prefix>/lib/python3/dist-packages when installed
// or <build>/lcm_types/lcm_gen/python in the build tree. Only third-party modules (cflib)
// come from the interpreter's own environment.

#include <sys/types.h>

#include <string>
#include <vector>

namespace nanotune::apps {

// $NANOTUNE_PYTHON, or python3.
std::string PythonInterpreter();

// The PYTHONPATH that finds the project's parts, then whatever $PYTHONPATH held.
std::string ProjectPythonPath();

// `python -m module args...` with the project's PYTHONPATH. Replaces this process.
[[noreturn]] void ExecPythonModule(const std::string& module, const std::vector<std::string>& args);

// The same as a child whose stdout is the returned pipe's read end (stderr is shared).
struct PythonChild {
  pid_t pid = -1;
  int stdout_fd = -1;
};
PythonChild SpawnPythonModule(const std::string& module, const std::vector<std::string>& args);

}  // namespace nanotune::apps
