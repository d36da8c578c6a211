#include "core/util/atomic_file.h"

#include <sys/stat.h>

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

// The rename would replace a device or FIFO node with a regular file. Every node here is
// made in a scratch folder: the link to /dev/null is what a wrong writer would replace
// (a rename replaces a link, not what it points to), so /dev/null itself is never at risk.
TEST(AtomicFileTest, ANodeThatIsNoRegularFileIsRefusedAndLeftAsItWas) {
  ScratchDir dir;
  const std::string fifo = dir.File("out.fifo");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const std::string link_to_null = dir.File("null.onnx");
  fs::create_symlink("/dev/null", link_to_null);
  for (const std::string& target : {fifo, link_to_null}) {
    try {
      WriteFileAtomically(target, "model", Overwrite::kYes);
      ADD_FAILURE() << target << " was written";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("'" + target + "'"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("not a regular file"), std::string::npos) << e.what();
    }
  }
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(fifo)));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(link_to_null)));
  EXPECT_TRUE(fs::is_character_file("/dev/null"));
  EXPECT_EQ(FilesIn(dir.path()), 2u);  // no temporary file left
}

TEST(AtomicFileTest, ANodeThatAppearsBeforeCommitIsNotReplaced) {
  ScratchDir dir;
  const std::string target = dir.File("frame.png");
  AtomicFile file(target, Overwrite::kYes);
  file.Write("png");
  ASSERT_EQ(::mkfifo(target.c_str(), 0600), 0);
  EXPECT_THROW(file.Commit(), std::runtime_error);
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(target)));
  EXPECT_EQ(FilesIn(dir.path()), 1u);
}

}  // namespace
}  // namespace nanotune
