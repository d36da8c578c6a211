#include "core/util/atomic_file.h"

#include <fcntl.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <system_error>

namespace nanotune {
namespace fs = std::filesystem;

namespace {

std::string Quoted(const std::string& path) { return "'" + path + "'"; }

std::string ErrnoText() { return std::strerror(errno); }

fs::path FolderOf(const std::string& path) {
  const fs::path parent = fs::path(path).parent_path();
  return parent.empty() ? fs::path(".") : parent;
}

constexpr std::string_view kTemporaryMarker = ".tmp-";
constexpr size_t kTemporaryRandomChars = 6;  // mkostemp's XXXXXX

// A device, FIFO or socket at the target must never be renamed over: as root
// `--out /dev/null --force` would replace the machine's /dev/null with a regular file.
// `follow_links` checks what a symbolic link points to (the constructor: a link to
// /dev/null is as wrong a target as /dev/null), or the name itself (Commit(): the rename
// replaces a link, never what it points to).
void RefuseNonRegularTarget(const std::string& path, bool follow_links) {
  struct stat info;
  const int result = follow_links ? ::stat(path.c_str(), &info) : ::lstat(path.c_str(), &info);
  if (result != 0) return;  // absent (or a dangling link): nothing is replaced
  if (S_ISREG(info.st_mode) || S_ISLNK(info.st_mode)) return;
  const char* kind = S_ISDIR(info.st_mode)    ? "a folder"
                     : S_ISCHR(info.st_mode)  ? "a character device"
                     : S_ISBLK(info.st_mode)  ? "a block device"
                     : S_ISFIFO(info.st_mode) ? "a FIFO"
                     : S_ISSOCK(info.st_mode) ? "a socket"
                                              : "not a regular file";
  throw std::runtime_error("cannot write " + Quoted(path) + ": it is " + kind +
                           ", not a regular file (nanotune writes only regular files)");
}

void FsyncFolder(const fs::path& folder) {
  const int fd = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;  // the rename is done; a folder we cannot open cannot be synced
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

AtomicFile::AtomicFile(std::string path, Overwrite overwrite)
    : path_(std::move(path)), overwrite_(overwrite) {
  if (path_.empty()) throw std::runtime_error("cannot write a file with an empty name");
  const fs::path folder = FolderOf(path_);
  std::error_code error;
  if (!fs::is_directory(folder, error)) {
    throw std::runtime_error("cannot write " + Quoted(path_) + ": folder " + Quoted(folder.string()) +
                             " does not exist");
  }
  if (fs::is_directory(path_, error)) {
    throw std::runtime_error("cannot write " + Quoted(path_) + ": it is a folder");
  }
  RefuseNonRegularTarget(path_, /*follow_links=*/true);
  if (overwrite_ == Overwrite::kNo && fs::exists(fs::symlink_status(path_, error))) {
    throw std::runtime_error(Quoted(path_) + " already exists (choose another name, or --force)");
  }
  std::string name = ".";  // appended piece by piece: GCC 12 warns (-Wrestrict) on "." + string
  name += fs::path(path_).filename().string();
  name += kTemporaryMarker;
  name.append(kTemporaryRandomChars, 'X');
  std::string pattern = (folder / name).string();
  fd_ = ::mkostemp(pattern.data(), O_CLOEXEC);
  if (fd_ < 0) {
    throw std::runtime_error("cannot write " + Quoted(path_) + ": cannot create a file in " +
                             Quoted(folder.string()) + ": " + ErrnoText());
  }
  // mkstemp makes the file 0600; a model or a log is as readable as any file the user
  // creates, so apply the usual umask.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  ::fchmod(fd_, 0666 & ~mask);
  temporary_path_ = pattern;
}

AtomicFile::~AtomicFile() { Discard(); }

std::optional<std::string> AtomicFile::TargetOfTemporary(const std::string& temporary_path) {
  const fs::path path(temporary_path);
  const std::string name = path.filename().string();
  const size_t suffix = kTemporaryMarker.size() + kTemporaryRandomChars;
  if (name.size() <= 1 + suffix || name[0] != '.' ||
      name.compare(name.size() - suffix, kTemporaryMarker.size(), kTemporaryMarker) != 0) {
    return std::nullopt;
  }
  return (path.parent_path() / name.substr(1, name.size() - 1 - suffix)).string();
}

void AtomicFile::Discard() noexcept {
  if (fd_ >= 0) {
    ::close(fd_);
    fd_ = -1;
  }
  if (!temporary_path_.empty()) {
    ::unlink(temporary_path_.c_str());
    temporary_path_.clear();
  }
}

void AtomicFile::Write(std::string_view bytes) {
  if (fd_ < 0) throw std::logic_error("AtomicFile::Write after Commit for " + Quoted(path_));
  while (!bytes.empty()) {
    const ssize_t written = ::write(fd_, bytes.data(), bytes.size());
    if (written < 0) {
      if (errno == EINTR) continue;
      const std::string reason = ErrnoText();
      Discard();
      throw std::runtime_error("writing " + Quoted(path_) + " failed: " + reason);
    }
    bytes.remove_prefix(static_cast<size_t>(written));
  }
}

void AtomicFile::Commit() {
  if (fd_ < 0) throw std::logic_error("AtomicFile::Commit twice for " + Quoted(path_));
  if (::fsync(fd_) != 0 || ::close(fd_) != 0) {
    fd_ = -1;
    const std::string reason = ErrnoText();
    Discard();
    throw std::runtime_error("writing " + Quoted(path_) + " failed: " + reason);
  }
  fd_ = -1;
  try {
    RefuseNonRegularTarget(path_, /*follow_links=*/false);  // one may have appeared since
  } catch (...) {
    Discard();
    throw;
  }
  int result;
  if (overwrite_ == Overwrite::kYes) {
    result = ::rename(temporary_path_.c_str(), path_.c_str());
  } else {
    result = ::renameat2(AT_FDCWD, temporary_path_.c_str(), AT_FDCWD, path_.c_str(), RENAME_NOREPLACE);
    if (result != 0 && (errno == EINVAL || errno == ENOSYS)) {
      // A file system without RENAME_NOREPLACE: link() fails on an existing target.
      result = ::link(temporary_path_.c_str(), path_.c_str());
    }
  }
  if (result != 0) {
    const std::string reason =
        errno == EEXIST ? "it already exists (choose another name, or --force)" : ErrnoText();
    Discard();
    throw std::runtime_error("cannot write " + Quoted(path_) + ": " + reason);
  }
  // After link() the temporary name is still there; after rename() unlink() is a no-op.
  ::unlink(temporary_path_.c_str());
  temporary_path_.clear();
  FsyncFolder(FolderOf(path_));
}

void WriteFileAtomically(const std::string& path, std::string_view contents, Overwrite overwrite) {
  AtomicFile file(path, overwrite);
  file.Write(contents);
  file.Commit();
}

void CheckOutputIsNotAnInput(const std::string& output, const std::vector<std::string>& inputs,
                             std::string_view output_flag) {
  std::error_code error;
  const fs::path out = fs::weakly_canonical(output, error);
  if (error) return;  // an unresolvable output cannot be an existing input
  for (const std::string& input : inputs) {
    if (input.empty()) continue;
    const fs::path in = fs::weakly_canonical(input, error);
    if (error) continue;
    if (in == out || (fs::exists(out, error) && fs::equivalent(in, out, error))) {
      throw std::invalid_argument(std::string(output_flag) + " " + Quoted(output) +
                                  " is also an input (" + Quoted(input) +
                                  "): an output must never overwrite what a command reads");
    }
  }
}

}  // namespace nanotune
