// Data-parallel training (core/train/shard_sum.h, the sharded step of trainer.cc) and
// checkpoints (core/train/checkpoint.h). The mpirun side: test/core_train/*.sh.
#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/nn/network.h"
#include "core/train/checkpoint.h"
#include "core/train/shard_sum.h"
#include "core/train/trainer.h"
#include "test/core_train/random_objective_util.h"

namespace nanotune::train {
namespace {

TEST(ShardRangesTest, ContiguousAndCoverEverything) {
  // 5 shards over 2 ranks: 0-1 and 2-4; 10 rows over 3 shards: 0-2, 3-5, 6-9.
  EXPECT_EQ(ShardsOfRank(5, 2, 0).begin, 0);
  EXPECT_EQ(ShardsOfRank(5, 2, 0).end, 2);
  EXPECT_EQ(ShardsOfRank(5, 2, 1).begin, 2);
  EXPECT_EQ(ShardsOfRank(5, 2, 1).end, 5);
  EXPECT_EQ(RowsOfShard(10, 3, 0).count(), 3);
  EXPECT_EQ(RowsOfShard(10, 3, 1).begin, 3);
  EXPECT_EQ(RowsOfShard(10, 3, 2).end, 10);
  EXPECT_EQ(RowsOfShard(1, 2, 0).count(), 0);  // a batch smaller than the shards
  EXPECT_EQ(RowsOfShard(1, 2, 1).count(), 1);
  EXPECT_THROW(ShardsOfRank(1, 2, 0), std::invalid_argument);
}

TEST(SumInShardOrderTest, SumsEachElementLeftToRightOverTheShards) {
  // Element 0: (1e8 + 1) rounds to 1e8 in float, minus 1e8 is 0, although the exact
  // sum is 1 (and 1e8 - 1e8 + 1 would give 1): the order is shard order, always.
  const std::vector<float> shards = {1e8f, 2.0f,    // shard 0
                                     1.0f, 3.0f,    // shard 1
                                     -1e8f, 4.0f};  // shard 2
  const std::vector<float> sum = SumInShardOrder(shards, 2, 3, nullptr);
  ASSERT_EQ(sum.size(), 2u);
  EXPECT_EQ(sum[0], 0.0f);
  EXPECT_EQ(sum[1], 9.0f);
  EXPECT_THROW(SumInShardOrder(shards, 2, 2, nullptr), std::invalid_argument);
}

nn::Network FreshNetwork(nn::BatchNormMode batch_norm, bool dropout = false) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 11));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kAll, .batch_norm = batch_norm, .dropout = dropout,
                             .dropout_seed = 3});
  return network;
}

TrainerOptions OneStep(int shards, int threads) {
  TrainerOptions options;
  options.epochs = 1;
  options.batch_size = 4;
  options.shuffle = false;
  options.progress = false;
  options.optimizer = OptimizerKind::kSgd;  // the step is -lr * gradient: the gradient shows
  options.sgd.lr = 1e-3;
  options.shards = shards;
  options.threads = threads;
  return options;
}

// Every trained parameter and running statistic, one after the other.
std::vector<float> State(const nn::Network& network) {
  std::vector<float> state;
  for (const nn::LayerParameters& layer : network.model().layers) {
    for (const nn::Tensor* t : {&layer.weight, &layer.bias, &layer.running_mean, &layer.running_var}) {
      state.insert(state.end(), t->data(), t->data() + t->size());
    }
  }
  return state;
}

TEST(ShardedStepTest, TheBitsDoNotDependOnTheThreads) {
  for (int shards : {3}) {  // uneven shards of 8 frames: 2, 3 and 3
    std::vector<float> first;
    for (int threads : {1, 2}) {
      nn::Network network = FreshNetwork(nn::BatchNormMode::kBatchStatistics, /*dropout=*/true);
      RandomObjective objective(8, 5);
      TrainerOptions options = OneStep(shards, threads);
      options.batch_size = 8;
      options.epochs = 2;
      options.optimizer = OptimizerKind::kAdam;
      Train(network, objective, options);
      if (first.empty()) {
        first = State(network);
      } else {
        EXPECT_EQ(State(network), first) << shards << " shards: 1 thread and 2 threads differ";
      }
    }
  }
}

TEST(ShardedStepTest, EachShardNormalisesByItsOwnStatistics) {
  // Two shards of two frames: the step must be -lr * (0.5 gA + 0.5 gB), where gA and gB
  // are the gradients of each half as a batch of its own (batch norm by the half's
  // statistics), and the running statistics the mean of each half's. The halves' share
  // is 0.5, a power of two, so scaling commutes with the backward exactly.
  RandomObjective objective(4, 5);
  std::vector<std::vector<float>> gradients;
  std::vector<std::vector<float>> running;
  for (int half = 0; half < 2; ++half) {
    nn::Network network = FreshNetwork(nn::BatchNormMode::kBatchStatistics);
    const std::vector<int64_t> items = {2 * half, 2 * half + 1};
    nn::Tensor images, grad;
    objective.MakeBatch(items, 0, &images);
    const nn::Tensor predictions = network.TrainingForward(images, 0);
    objective.Loss(predictions, &grad);
    network.Backward(grad);
    std::vector<float> g;
    for (const nn::TrainedParameter& p : network.TrainedParameters()) g.insert(g.end(), p.grad->data(), p.grad->data() + p.grad->size());
    gradients.push_back(g);
    std::vector<float> r;
    for (const nn::LayerParameters& layer : network.model().layers) {
      r.insert(r.end(), layer.running_mean.data(), layer.running_mean.data() + layer.running_mean.size());
      r.insert(r.end(), layer.running_var.data(), layer.running_var.data() + layer.running_var.size());
    }
    running.push_back(r);
  }
  nn::Network initial = FreshNetwork(nn::BatchNormMode::kBatchStatistics);
  std::vector<float> expected;
  size_t at = 0;
  for (const nn::TrainedParameter& p : initial.TrainedParameters()) {
    for (int64_t i = 0; i < p.value->size(); ++i, ++at) {
      const float g = 0.5f * gradients[0][at] + 0.5f * gradients[1][at];
      expected.push_back((*p.value)[i] - 1e-3f * g);
    }
  }
  nn::Network sharded = FreshNetwork(nn::BatchNormMode::kBatchStatistics);
  Train(sharded, objective, OneStep(2, 1));
  std::vector<float> trained;
  for (const nn::TrainedParameter& p : sharded.TrainedParameters()) trained.insert(trained.end(), p.value->data(), p.value->data() + p.value->size());
  EXPECT_EQ(trained, expected);
  std::vector<float> combined;
  for (const nn::LayerParameters& layer : sharded.model().layers) {
    combined.insert(combined.end(), layer.running_mean.data(), layer.running_mean.data() + layer.running_mean.size());
    combined.insert(combined.end(), layer.running_var.data(), layer.running_var.data() + layer.running_var.size());
  }
  ASSERT_EQ(combined.size(), running[0].size());
  ASSERT_FALSE(combined.empty());
  for (size_t i = 0; i < combined.size(); ++i) {
    ASSERT_EQ(combined[i], 0.5f * running[0][i] + 0.5f * running[1][i]) << "running statistic " << i;
  }
}

// The trained parameters' gradients, one after the other, of a forward and backward of
// `items` (the output gradient scaled by `share`, as the sharded step does).
std::vector<float> Gradient(RandomObjective& objective, const std::vector<int64_t>& items, float share) {
  nn::Network network = FreshNetwork(nn::BatchNormMode::kRunningStatistics);
  nn::Tensor images, grad;
  objective.MakeBatch(items, 0, &images);
  objective.Loss(network.TrainingForward(images, 0), &grad);
  for (int64_t i = 0; i < grad.size(); ++i) grad[i] *= share;
  network.Backward(grad);
  std::vector<float> g;
  for (const nn::TrainedParameter& p : network.TrainedParameters()) g.insert(g.end(), p.grad->data(), p.grad->data() + p.grad->size());
  return g;
}

// The largest |difference| between the batch's gradient and the sum in shard order of
// its shards' scaled gradients (the sharded step's, see the test above), relative to
// the largest |gradient|.
double RelativeGradientGap(int shards, int batch) {
  RandomObjective objective(batch, 5);
  std::vector<int64_t> all(batch);
  for (int i = 0; i < batch; ++i) all[i] = i;
  const std::vector<float> plain = Gradient(objective, all, 1.0f);
  std::vector<float> per_shard;
  for (int s = 0; s < shards; ++s) {
    const RowRange rows = RowsOfShard(batch, shards, s);
    const std::vector<int64_t> items(all.begin() + rows.begin, all.begin() + rows.end);
    const std::vector<float> g = Gradient(objective, items, static_cast<float>(static_cast<double>(rows.count()) / batch));
    per_shard.insert(per_shard.end(), g.begin(), g.end());
  }
  const std::vector<float> sharded = SumInShardOrder(per_shard, static_cast<int64_t>(plain.size()), shards, nullptr);
  double gap = 0.0, largest = 0.0;
  for (size_t i = 0; i < plain.size(); ++i) {
    gap = std::max(gap, std::abs(static_cast<double>(plain[i]) - sharded[i]));
    largest = std::max(largest, std::abs(static_cast<double>(plain[i])));
  }
  return gap / largest;
}

TEST(ShardedStepTest, WithoutBatchStatisticsTheShardedGradientIsThePlainOneUpToRounding) {
  // With running-statistics batch norm and no dropout the shards' scaled gradients sum
  // to the batch's gradient in exact arithmetic; in float the sums are taken in another
  // order. Measured on this machine: 1.2e-7 to 2.4e-7 of the largest gradient (one or
  // two float ulps of it) for 2, 3 and 6 shards; the bound allows 4 times that.
  for (int shards : {2, 3, 6}) {
    const double gap = RelativeGradientGap(shards, 6);
    EXPECT_LT(gap, 1e-6) << shards << " shards";
    RecordProperty("relative_gap_" + std::to_string(shards), std::to_string(gap));
    std::printf("%d shards: largest gradient difference %.3g of the largest gradient\n", shards, gap);
  }
}

TEST(ShardedStepTest, EmptyShardsAddNothing) {
  // Batches of one frame over two shards: shard 0 is always empty (it has not even run a
  // backward), shard 1 takes the frame with a share of 1, so the trained parameters are
  // the plain run's (batch statistics normalise the same frame; no dropout).
  RandomObjective objective(3, 5);
  TrainerOptions options = OneStep(1, 1);
  options.batch_size = 1;
  options.epochs = 2;
  nn::Network plain = FreshNetwork(nn::BatchNormMode::kBatchStatistics);
  Train(plain, objective, options);
  options.shards = 2;
  nn::Network sharded = FreshNetwork(nn::BatchNormMode::kBatchStatistics);
  Train(sharded, objective, options);
  const std::vector<nn::TrainedParameter> a = plain.TrainedParameters(), b = sharded.TrainedParameters();
  ASSERT_EQ(a.size(), b.size());
  for (size_t p = 0; p < a.size(); ++p) {
    const std::vector<float> va(a[p].value->data(), a[p].value->data() + a[p].value->size());
    const std::vector<float> vb(b[p].value->data(), b[p].value->data() + b[p].value->size());
    EXPECT_EQ(va, vb) << a[p].name;
  }
}

TEST(ShardedStepTest, OneShardIsThePlainStep) {
  nn::Network a = FreshNetwork(nn::BatchNormMode::kBatchStatistics, true);
  nn::Network b = FreshNetwork(nn::BatchNormMode::kBatchStatistics, true);
  RandomObjective objective(8, 5);
  TrainerOptions options = OneStep(1, 1);
  options.epochs = 2;
  Train(a, objective, options);
  Train(b, objective, options);
  EXPECT_EQ(State(a), State(b));
}

TEST(TrainerResumeTest, ResumingAfterAnEpochGivesTheBitsOfTheStraightRun) {
  for (int shards : {1, 2}) {
    RandomObjective objective(8, 5);
    TrainerOptions options = OneStep(shards, 1);
    options.epochs = 3;
    options.shuffle = true;
    options.optimizer = OptimizerKind::kAdam;
    nn::Network straight = FreshNetwork(nn::BatchNormMode::kBatchStatistics, true);
    Train(straight, objective, options);

    nn::Network first = FreshNetwork(nn::BatchNormMode::kBatchStatistics, true);
    TrainerOptions::Resume resume;
    nn::Model after_one;
    Train(first, objective, options, [&](const EpochReport& report) {
      resume = {report.epoch, report.steps_done, dynamic_cast<const Adam&>(*report.optimizer).moments()};
      after_one = first.model();
      return false;  // as if killed after epoch 1
    });
    ASSERT_EQ(resume.epochs_done, 1);
    // Through the checkpoint's bytes, as `pretrain --resume` does.
    TrainingCheckpoint checkpoint{{{"seed", 0}}, resume.epochs_done, resume.steps_done, {}, {}, after_one, resume.adam};
    const TrainingCheckpoint read = DecodeCheckpoint(EncodeCheckpoint(checkpoint), after_one, "test.ckpt");
    TrainerOptions::Resume from{read.epochs_done, read.steps_done, read.adam};
    nn::Network resumed(read.model);
    resumed.ConfigureTraining(first.training_config());
    options.resume = &from;
    Train(resumed, objective, options);
    EXPECT_EQ(State(resumed), State(straight)) << shards << " shards";
  }
}

TEST(CheckpointTest, RoundTripsAndRefusesWhatIsNotOne) {
  const nn::Model model = nn::InitModel(nn::FrontnetSpec(), 4);
  TrainingCheckpoint checkpoint;
  checkpoint.run = {{"batch", 32}, {"seed", 7}};
  checkpoint.epochs_done = 2;
  checkpoint.steps_done = 17;
  checkpoint.next_order = {3, 1, 2, 0};
  checkpoint.bookkeeping = {{"best_epoch", 1}};
  checkpoint.model = model;
  checkpoint.model.layers[0].weight[5] = 0.25f;
  Adam::Moments moments{nn::Tensor(nn::Shape{3, 1, 1, 1}, 0.5f), nn::Tensor(nn::Shape{3, 1, 1, 1}, 2.0f), 17};
  checkpoint.adam["fc.weight"] = moments;
  const std::string bytes = EncodeCheckpoint(checkpoint);
  const TrainingCheckpoint read = DecodeCheckpoint(bytes, model, "x.ckpt");
  EXPECT_EQ(read.run, checkpoint.run);
  EXPECT_EQ(read.epochs_done, 2);
  EXPECT_EQ(read.steps_done, 17u);
  EXPECT_EQ(read.next_order, checkpoint.next_order);
  EXPECT_EQ(read.model.layers[0].weight[5], 0.25f);
  ASSERT_EQ(read.adam.count("fc.weight"), 1u);
  EXPECT_EQ(read.adam.at("fc.weight").step, 17);
  EXPECT_EQ(read.adam.at("fc.weight").v[2], 2.0f);

  EXPECT_THROW(DecodeCheckpoint(bytes.substr(0, bytes.size() - 1), model, "x.ckpt"), std::runtime_error);
  EXPECT_THROW(DecodeCheckpoint("not a checkpoint", model, "x.ckpt"), std::runtime_error);
  try {
    CheckSameRun(checkpoint.run, {{"batch", 16}}, "x.ckpt");
    FAIL() << "another batch size must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("batch is 16"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace nanotune::train
