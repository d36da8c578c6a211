#include "apps/nanotune/python_parts.h"

#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <system_error>

#include "apps/nanotune/data_dir.h"

namespace nanotune::apps {
namespace fs = std::filesystem;
namespace {

std::vector<char*> Argv(const std::string& interpreter, const std::string& module, const std::vector<std::string>& args,
                        std::vector<std::string>* storage) {
  *storage = {interpreter, "-m", module};
  storage->insert(storage->end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : *storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  return argv;
}

[[noreturn]] void Exec(const std::string& module, const std::vector<std::string>& args) {
  setenv("PYTHONPATH", ProjectPythonPath().c_str(), 1);
  setenv("PYTHONUNBUFFERED", "1", 1);
  std::vector<std::string> storage;
  const std::string interpreter = PythonInterpreter();
  std::vector<char*> argv = Argv(interpreter, module, args, &storage);
  execvp(argv[0], argv.data());
  std::cerr << "nanotune: cannot run the Python interpreter '" << interpreter << "' (" << std::strerror(errno)
            << "); set NANOTUNE_PYTHON to one\n";
  _exit(127);
}

}  // namespace

std::string PythonInterpreter() {
  const char* named = std::getenv("NANOTUNE_PYTHON");
  return named != nullptr && *named != '\0' ? named : "python3";
}

std::string ProjectPythonPath() {
  const fs::path data = DataDir();
  const fs::path prefix = data.parent_path().parent_path();
  std::string path = (data / "python").string();
  std::error_code error;
  for (const fs::path& bindings : {prefix / "lib" / "python3" / "dist-packages", prefix / "lcm_types" / "lcm_gen" / "python"}) {
    if (fs::is_directory(bindings / "nanotune_msgs", error)) {
      path += ":" + bindings.string();
      break;
    }
  }
  if (const char* user = std::getenv("PYTHONPATH"); user != nullptr && *user != '\0') path += std::string(":") + user;
  return path;
}

void ExecPythonModule(const std::string& module, const std::vector<std::string>& args) {
  std::cout.flush();
  Exec(module, args);
}

PythonChild SpawnPythonModule(const std::string& module, const std::vector<std::string>& args) {
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error(std::string("cannot create a pipe: ") + std::strerror(errno));
  std::cout.flush();
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error(std::string("cannot fork: ") + std::strerror(errno));
  if (pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    close(fds[0]);
    close(fds[1]);
    Exec(module, args);
  }
  close(fds[1]);
  return {pid, fds[0]};
}

}  // namespace nanotune::apps
