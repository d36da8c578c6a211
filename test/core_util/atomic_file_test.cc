#include "core/util/atomic_file.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "test/common/flight_test_util.h"

namespace nanotune {
namespace {

namespace fs = std::filesystem;
using data::testing::ScratchDir;

std::string Contents(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

size_t FilesIn(const fs::path& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), fs::directory_iterator()));
}

TEST(AtomicFileTest, TheTargetAppearsOnlyAtCommit) {
  ScratchDir dir;
  const std::string target = dir.File("model.onnx");
  AtomicFile file(target, Overwrite::kNo);
  file.Write("abc");
  EXPECT_FALSE(fs::exists(target));
  EXPECT_TRUE(fs::exists(file.temporary_path()));
  file.Commit();
  EXPECT_EQ(Contents(target), "abc");
  EXPECT_EQ(FilesIn(dir.path()), 1u);  // the temporary file became the target
}

TEST(AtomicFileTest, AnUncommittedWriterLeavesNothing) {
  ScratchDir dir;
  WriteFileAtomically(dir.File("old"), "kept", Overwrite::kNo);
  {
    AtomicFile file(dir.File("old"), Overwrite::kYes);
    file.Write("lost");
  }
  EXPECT_EQ(Contents(dir.File("old")), "kept");
  EXPECT_EQ(FilesIn(dir.path()), 1u);
}

TEST(AtomicFileTest, ATargetThatExistsIsNeverReplacedWithoutOverwrite) {
  ScratchDir dir;
  WriteFileAtomically(dir.File("log"), "first", Overwrite::kNo);
  EXPECT_THROW(AtomicFile(dir.File("log"), Overwrite::kNo), std::runtime_error);
  EXPECT_THROW(WriteFileAtomically(dir.File("log"), "second", Overwrite::kNo), std::runtime_error);
  EXPECT_EQ(Contents(dir.File("log")), "first");
  WriteFileAtomically(dir.File("log"), "second", Overwrite::kYes);
  EXPECT_EQ(Contents(dir.File("log")), "second");
}

TEST(AtomicFileTest, ATemporaryFileNamesItsTarget) {
  ScratchDir dir;
  for (const std::string name : {"a.lcmlog", "x", ".hidden", "two.tmp-parts"}) {
    AtomicFile file(dir.File(name), Overwrite::kNo);
    EXPECT_EQ(AtomicFile::TargetOfTemporary(file.temporary_path()), dir.File(name)) << name;
  }
  // Names a user might give their own files are not mistaken for ours.
  for (const std::string name : {"a.lcmlog", ".a.lcmlog", "a.lcmlog.tmp-123456", ".tmp-123456", ".a.tmp-12345",
                                 ".a.tmp_123456"}) {
    EXPECT_EQ(AtomicFile::TargetOfTemporary(dir.File(name)), std::nullopt) << name;
  }
}

}  // namespace
}  // namespace nanotune
