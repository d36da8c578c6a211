// The model store: atomic, checksummed model files; the last good model on start; a
// corrupt file reported and skipped.
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <unistd.h>

#include "core/nn/model_spec.h"
#include "services/model_store.h"

namespace nanotune::services {
namespace {

namespace fs = std::filesystem;

std::string FreshStorePath(const std::string& name) {
  const std::string dir = ::testing::TempDir() + "/nanotune_store_" + name + "_" + std::to_string(::getpid());
  fs::remove_all(dir);
  return dir;
}

float FirstWeight(const nn::Model& model) { return model.layers[0].weight[0]; }

TEST(ModelStore, LastGoodModelSurvivesARestartAndACorruptFileIsSkipped) {
  const std::string dir = FreshStorePath("corrupt");
  const nn::Model a = nn::InitModel(nn::FrontnetSpec(), 1);
  const nn::Model b = nn::InitModel(nn::FrontnetSpec(), 2);
  ASSERT_NE(FirstWeight(a), FirstWeight(b));
  std::string id_a, id_b;
  {
    ModelStore store(dir);
    id_a = store.Add(a, "base", "");
    store.MakeLive(id_a);
    id_b = store.Add(b, "ft", id_a);
    store.MakeLive(id_b);
    EXPECT_EQ(store.Add(b, "ft", id_a), id_b);  // same bytes, same id
  }
  {
    ModelStore store(dir);
    auto live = store.LoadLastGood();
    ASSERT_TRUE(live);
    EXPECT_EQ(live->id, id_b);
    EXPECT_EQ(FirstWeight(*live->model), FirstWeight(b));
    EXPECT_TRUE(store.Problems().empty());
  }
  // Flip one byte in the middle of b's file: its checksum no longer matches.
  const std::string path_b = dir + "/models/" + id_b + ".onnx";
  {
    std::fstream file(path_b, std::ios::in | std::ios::out | std::ios::binary);
    file.seekg(static_cast<std::streamoff>(fs::file_size(path_b) / 2));
    char c;
    file.get(c);
    file.seekp(static_cast<std::streamoff>(fs::file_size(path_b) / 2));
    file.put(static_cast<char>(c ^ 0x40));
  }
  {
    ModelStore store(dir);
    auto live = store.LoadLastGood();
    ASSERT_TRUE(live);
    EXPECT_EQ(live->id, id_a);
    EXPECT_EQ(FirstWeight(*live->model), FirstWeight(a));
    ASSERT_EQ(store.Problems().size(), 1u);
    EXPECT_NE(store.Problems()[0].find("corrupt"), std::string::npos) << store.Problems()[0];
  }
  fs::remove(dir + "/models/" + id_a + ".onnx");
  {
    ModelStore store(dir);
    EXPECT_FALSE(store.LoadLastGood());
    EXPECT_EQ(store.Problems().size(), 2u);
  }
}

TEST(ModelStore, RollbackReturnsToThePreviousLiveModel) {
  const std::string dir = FreshStorePath("rollback");
  std::string a;
  {
    ModelStore store(dir);
    EXPECT_FALSE(store.Rollback());
    a = store.Add(nn::InitModel(nn::FrontnetSpec(), 1), "base", "");
    store.MakeLive(a);
    const std::string b = store.Add(nn::InitModel(nn::FrontnetSpec(), 2), "ft", a);
    store.MakeLive(b);
    auto back = store.Rollback();
    ASSERT_TRUE(back);
    EXPECT_EQ(back->id, a);
    EXPECT_EQ(store.live_id(), a);
  }
  EXPECT_EQ(ModelStore(dir).LoadLastGood()->id, a);  // after a restart
}

TEST(ModelStore, OneStoreHoldsItsDirectoryAtATime) {
  const std::string dir = FreshStorePath("lock");
  {
    ModelStore first(dir);
    try {
      ModelStore second(dir);
      ADD_FAILURE() << "a second store opened " << dir;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("is locked"), std::string::npos) << e.what();
    }
  }
  // A bad journal fails the constructor after it took the lock; the lock is released.
  std::ofstream(dir + "/journal.json") << "{not json";
  EXPECT_THROW(ModelStore{dir}, std::runtime_error);
  fs::remove(dir + "/journal.json");
  EXPECT_NO_THROW(ModelStore{dir});
}

TEST(ModelStore, NonFiniteParametersAreDetected) {
  nn::Model model = nn::InitModel(nn::FrontnetSpec(), 1);
  EXPECT_TRUE(AllParametersFinite(model));
  model.layers.back().bias[0] = std::nanf("");
  EXPECT_FALSE(AllParametersFinite(model));
}

}  // namespace
}  // namespace nanotune::services
