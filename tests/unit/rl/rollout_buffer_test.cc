#include "core/rl/rollout_buffer.h"

#include <algorithm>
#include <cmath>
#include <map>

#include <gtest/gtest.h>

namespace scfl::rl {
namespace {

using nn::Matrix;
using nn::Vector;

TEST(RolloutBufferTest, StoresStepsAndExtractsMatrices) {
  RolloutBuffer buf(3, 5);
  for (int t = 0; t < 4; ++t) {
    Vector obs = Vector::Constant(3, t);
    obs(0) = -t;
    Vector r(5);
    r << t, 10 * t, 0.5, -1, t * t;
    ASSERT_TRUE(buf.Add(obs, t % 2, -0.1 * t, r, t == 3).ok());
  }
  EXPECT_EQ(buf.size(), 4);
  const Matrix obs = buf.Observations();
  ASSERT_EQ(obs.rows(), 3);
  ASSERT_EQ(obs.cols(), 4);
  EXPECT_EQ(obs(0, 2), -2);
  EXPECT_EQ(obs(2, 3), 3);
  const Matrix rewards = buf.Rewards();
  ASSERT_EQ(rewards.rows(), 4);
  ASSERT_EQ(rewards.cols(), 5);
  EXPECT_EQ(rewards(2, 1), 20);
  EXPECT_EQ(rewards(3, 4), 9);
  EXPECT_EQ(buf.LogProbs()(3), static_cast<nn::Scalar>(-0.1 * 3));  // stored as given, in Scalar
  EXPECT_EQ(buf.actions(), (std::vector<int>{0, 1, 0, 1}));
  EXPECT_EQ(buf.dones(), (std::vector<bool>{false, false, false, true}));
  buf.Clear();
  EXPECT_TRUE(buf.empty());
  EXPECT_EQ(buf.Observations().cols(), 0);
}

TEST(RolloutBufferTest, AddRejectsMalformedSteps) {
  RolloutBuffer buf(2, 5);
  EXPECT_FALSE(buf.Add(Vector::Zero(3), 0, 0, Vector::Zero(5), false).ok());
  EXPECT_FALSE(buf.Add(Vector::Zero(2), 0, 0, Vector::Zero(4), false).ok());
  EXPECT_FALSE(buf.Add(Vector::Zero(2), -1, 0, Vector::Zero(5), false).ok());
  EXPECT_FALSE(buf.Add(Vector::Zero(2), 0, NAN, Vector::Zero(5), false).ok());
  EXPECT_EQ(buf.size(), 0);  // nothing half-stored
}

TEST(RolloutBufferTest, MinibatchGathersTheRequestedRows) {
  RolloutBuffer buf(2, 1);
  for (int t = 0; t < 5; ++t) {
    ASSERT_TRUE(buf.Add(Vector::Constant(2, t), 4 - t, -t, Vector::Constant(1, t), false).ok());
  }
  Matrix adv(5, 2);
  for (int t = 0; t < 5; ++t) adv.row(t) << 100 + t, 200 + t;
  absl::StatusOr<PpoMinibatch> mb = buf.Minibatch({3, 0, 4}, adv);
  ASSERT_TRUE(mb.ok()) << mb.status();
  EXPECT_EQ(mb->obs(1, 0), 3);
  EXPECT_EQ(mb->obs(0, 2), 4);
  EXPECT_EQ(mb->actions, (std::vector<int>{1, 4, 0}));
  EXPECT_EQ(mb->old_log_probs(1), 0);
  EXPECT_EQ(mb->advantages(0, 1), 203);
  EXPECT_EQ(mb->advantages(2, 0), 104);
  EXPECT_FALSE(buf.Minibatch({5}, adv).ok());
  EXPECT_FALSE(buf.Minibatch({}, adv).ok());
  EXPECT_FALSE(buf.Minibatch({0}, Matrix::Zero(4, 1)).ok());
}

TEST(MinibatchIndicesTest, PartitionsASeededPermutation) {
  Rng rng(5);
  const auto batches = MinibatchIndices(150, 64, rng);
  ASSERT_EQ(batches.size(), 3u);
  EXPECT_EQ(batches[0].size(), 64u);
  EXPECT_EQ(batches[2].size(), 22u);
  std::vector<int> all;
  for (const auto& b : batches) all.insert(all.end(), b.begin(), b.end());
  std::vector<int> sorted = all;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 150; ++i) ASSERT_EQ(sorted[i], i);
  EXPECT_FALSE(std::is_sorted(all.begin(), all.end()));  // actually shuffled
  Rng same(5);
  EXPECT_EQ(MinibatchIndices(150, 64, same), batches);  // deterministic per seed
  EXPECT_NE(MinibatchIndices(150, 64, rng), batches);   // fresh order at the next call
  EXPECT_TRUE(MinibatchIndices(0, 64, rng).empty());
}

// Fisher-Yates must be uniform: over 24000 shuffles of 3 elements each of the 6 orders appears
// ~4000 times; chi^2 with 5 degrees of freedom below its 0.999 quantile 20.5.
TEST(MinibatchIndicesTest, PermutationsAreUniform) {
  Rng rng = Rng::Stream(7, "perm-test");
  std::map<std::vector<int>, int> counts;
  const int draws = 24000;
  for (int i = 0; i < draws; ++i) ++counts[MinibatchIndices(3, 3, rng)[0]];
  ASSERT_EQ(counts.size(), 6u);
  double chi2 = 0;
  for (const auto& [perm, c] : counts) chi2 += (c - draws / 6.0) * (c - draws / 6.0) / (draws / 6.0);
  EXPECT_LT(chi2, 20.5);
}

}  // namespace
}  // namespace scfl::rl
