#pragma once
// The one way nanotune writes a file that someone may be reading, or that must not be
// lost: into a uniquely named temporary file beside the target (so two runs never
// collide and a user's own `X.tmp` is never touched), flushed to disk with fsync, then
// renamed over the target in one step. Until Commit() succeeds the target is untouched;
// a writer destroyed without a Commit() (an exception, an early return) removes its
// temporary file, so a failed run leaves nothing behind. Only regular files are
// written: a target that is a device, FIFO or socket (or a link to one) is refused, since
// the rename would replace the node itself (as root, `--out /dev/null --force` would
// break /dev/null for the whole machine).

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace nanotune {

enum class Overwrite {
  kNo,   // Commit() fails if the target exists (checked atomically where the FS allows)
  kYes,  // Commit() replaces an existing target
};

class AtomicFile {
 public:
  // Creates the temporary file in the target's folder. Throws std::runtime_error naming
  // the path when the folder does not exist or is not writable, when the target exists
  // and is not a regular file (checked again at Commit()), and, with
  // Overwrite::kNo, when the target exists already (checked again at Commit()).
  AtomicFile(std::string path, Overwrite overwrite);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  // Appends bytes. Throws std::runtime_error naming the target (a full disk, say).
  void Write(std::string_view bytes);
  // fsync, rename onto the target, fsync the folder. Throws std::runtime_error naming
  // the target on failure; the temporary file is removed then.
  void Commit();

  const std::string& path() const { return path_; }
  const std::string& temporary_path() const { return temporary_path_; }

  // The target that a temporary file of this class was named for ("DIR/.NAME.tmp-XXXXXX"
  // stands for "DIR/NAME"), or nullopt when `temporary_path` is not named like one. It
  // lets a restart find what a killed writer left behind (services' collections).
  static std::optional<std::string> TargetOfTemporary(const std::string& temporary_path);

 private:
  void Discard() noexcept;

  std::string path_;
  std::string temporary_path_;
  Overwrite overwrite_;
  int fd_ = -1;
};

// Writes `contents` to `path` through an AtomicFile.
void WriteFileAtomically(const std::string& path, std::string_view contents, Overwrite overwrite);

// Throws std::invalid_argument when `output` names the same file as one of `inputs`
// (after resolving links, `.` and `..`, whether or not the output exists yet), so that
// no flag combination can make a command write over what it reads.
void CheckOutputIsNotAnInput(const std::string& output, const std::vector<std::string>& inputs,
                             std::string_view output_flag = "--out");

}  // namespace nanotune
