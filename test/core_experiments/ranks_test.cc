// The pieces of the MPI spread that need no MPI: the assignment of runs to ranks and
// the input digest. (The mpirun run itself: mpi_matches_serial.sh, a ctest test.)
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/experiments/input_digest.h"
#include "core/experiments/mpi_ranks.h"
#include "core/experiments/ranks.h"

namespace nanotune::experiments {
namespace {

TEST(AssignRunsTest, LargestFirstToTheLeastLoadedRank) {
  // By hand: 5 -> rank 0 (0,0); 4 -> rank 1 (5,0); 3 -> rank 1 (5,4); 3 -> rank 0 (5,7);
  // 1 -> rank 1 (8,7). Loads 8 and 8.
  EXPECT_EQ(AssignRuns({5, 4, 3, 3, 1}, 2), (std::vector<int>{0, 1, 1, 0, 1}));
  // Ties go to the first of the equal costs and the lowest rank.
  EXPECT_EQ(AssignRuns({1, 1, 1}, 2), (std::vector<int>{0, 1, 0}));
  EXPECT_EQ(AssignRuns({2, 7}, 1), (std::vector<int>{0, 0}));
  EXPECT_TRUE(AssignRuns({}, 4).empty());
  // More ranks than runs: each run on its own rank.
  EXPECT_EQ(AssignRuns({1, 2}, 3), (std::vector<int>{1, 0}));
}

TEST(InputDigestTest, Sha256OfKnownTextsAndFiles) {
  // FIPS 180-2's examples.
  EXPECT_EQ(Sha256("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  const auto path = std::filesystem::temp_directory_path() / ("nanotune_digest_" + std::to_string(::getpid()));
  std::ofstream(path, std::ios::binary) << "abc";
  EXPECT_EQ(FileSha256(path.string()), Sha256("abc"));
  std::filesystem::remove(path);
  EXPECT_THROW(FileSha256(path.string()), std::runtime_error);
  // The digest is the head of the SHA-256 of the parts, one a line.
  EXPECT_EQ(InputDigest({"a", "bc"}), Sha256("a\nbc\n").substr(0, 16));
  EXPECT_NE(InputDigest({"ab", "c"}), InputDigest({"a", "bc"}));
}

TEST(MpiRanksTest, NoMpiWithoutALauncher) {
  // ctest does not run this binary under mpirun: the plain command never opens MPI.
  if (LaunchedByMpi()) GTEST_SKIP() << "started by an MPI launcher";
  EXPECT_EQ(StartMpiIfLaunched(), nullptr);
}

}  // namespace
}  // namespace nanotune::experiments
