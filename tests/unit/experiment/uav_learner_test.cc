#include "core/experiment/uav_learner.h"

#include <cmath>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "core/experiment/networks.h"
#include "core/nn/categorical.h"
#include "core/rl/ppo.h"
#include "tests/unit/tolerance.h"

namespace scfl::experiment {
namespace {

// Two computations of the same sums in another order (the Gram path and the explicit one, a mean in
// float32 and in double): 1e-12 with double networks; in float32 ~10 roundings of O(1) values
// (eps 6e-8) over a few hundred terms, so 2e-6 (a wrong term is O(1e-1) or more off).
constexpr double kSameSumsTol = testing::Tol(1e-12, 2e-6);

using ::testing::HasSubstr;

constexpr int kObs = 4;
constexpr int kK = 5;

UavLearnerOptions SmallOptions() {
  UavLearnerOptions o;
  o.obs_dim = kObs;
  o.num_actions = 7;
  o.num_objectives = kK;
  o.actor_hidden = {8};
  return o;
}

nn::Vector InitialActor(uint64_t seed = 7) {
  Rng rng(seed);
  // A larger output gain than the default so the policy is far from uniform and gradients are big.
  nn::MlpSpec spec = ActorSpec(kObs, 7, {8});
  spec.output_gain = 1.0;
  return nn::Mlp(spec, rng).params();
}

MethodSpec Method(const char* name) { return *FindMethod(name); }

nn::Vector Weights() {
  nn::Vector w(kK);
  w << 0.2, 0.3, 0.8, 1.2, 0.8;
  return w;
}

// Fills a learner with T steps of seeded observations, sampled actions and rewards.
void Fill(UavLearner* learner, int steps, uint64_t seed) {
  Rng rng(seed);
  for (int t = 0; t < steps; ++t) {
    nn::Vector obs(kObs);
    for (int j = 0; j < kObs; ++j) obs[j] = rng.Uniform(-1, 1);
    absl::StatusOr<Action> a = learner->Act(obs, false, rng);
    ASSERT_TRUE(a.ok()) << a.status();
    nn::Vector r(kK);
    for (int k = 0; k < kK; ++k) r[k] = rng.Normal(k, 1.0 + k);
    ASSERT_TRUE(learner->Store(obs, a->action, a->log_prob, r).ok());
  }
}

nn::Matrix RandomAdvantages(int t_count, uint64_t seed) {
  Rng rng(seed);
  nn::Matrix a(t_count, kK);
  for (int t = 0; t < t_count; ++t)
    for (int k = 0; k < kK; ++k) a(t, k) = rng.Normal();
  return a;
}

TEST(UavLearnerTest, CreateValidatesItsInputs) {
  EXPECT_TRUE(UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor()).ok());
  auto bad_size = UavLearner::Create(0, SmallOptions(), Method("scfl"), nn::Vector::Zero(3));
  ASSERT_FALSE(bad_size.ok());
  EXPECT_THAT(bad_size.status().message(), HasSubstr("actor_params"));
  nn::Vector nan = InitialActor();
  nan[2] = std::nan("");
  EXPECT_FALSE(UavLearner::Create(0, SmallOptions(), Method("scfl"), nan).ok());
  EXPECT_FALSE(UavLearner::Create(-1, SmallOptions(), Method("scfl"), InitialActor()).ok());
  auto maddpg = UavLearner::Create(0, SmallOptions(), Method("fed_maddpg"), InitialActor());
  ASSERT_FALSE(maddpg.ok());
  EXPECT_THAT(maddpg.status().message(), HasSubstr("learner kind"));
  UavLearnerOptions bad = SmallOptions();
  bad.obs_dim = 0;
  auto bad_obs = UavLearner::Create(0, bad, Method("scfl"), InitialActor());
  ASSERT_FALSE(bad_obs.ok());
  EXPECT_THAT(bad_obs.status().message(), HasSubstr("obs_dim"));
}

TEST(UavLearnerTest, ActReturnsTheLogProbOfTheChosenAction) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  nn::Vector obs(kObs);
  obs << 0.3, -0.5, 0.9, 0.1;
  const nn::Matrix logits = learner->actor().Forward(nn::Matrix(obs));
  const nn::Matrix logp = nn::LogSoftmax(logits);
  Rng rng(3);
  auto greedy = learner->Act(obs, true, rng);
  ASSERT_TRUE(greedy.ok());
  EXPECT_EQ(greedy->action, nn::Greedy(logits.col(0)));
  EXPECT_DOUBLE_EQ(greedy->log_prob, logp(greedy->action, 0));
  // Sampling: the empirical frequencies follow softmax(logits) (seeded, 20000 draws).
  std::vector<int> counts(7, 0);
  for (int n = 0; n < 20000; ++n) {
    auto a = learner->Act(obs, false, rng);
    ASSERT_TRUE(a.ok());
    EXPECT_DOUBLE_EQ(a->log_prob, logp(a->action, 0));
    ++counts[a->action];
  }
  for (int a = 0; a < 7; ++a) {
    const double p = std::exp(logp(a, 0));
    EXPECT_NEAR(counts[a] / 20000.0, p, 4.0 * std::sqrt(p * (1 - p) / 20000.0) + 1e-4);
  }
  auto bad = learner->Act(nn::Vector::Zero(kObs + 1), true, rng);
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("obs"));
}

TEST(UavLearnerTest, StoreRefusesMalformedTransitionsAndStoresNothing) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  const nn::Vector obs = nn::Vector::Zero(kObs), r = nn::Vector::Ones(kK);
  EXPECT_TRUE(learner->Store(obs, 3, -1.0, r).ok());
  EXPECT_THAT(learner->Store(obs, 7, -1.0, r).message(), HasSubstr("action"));
  EXPECT_FALSE(learner->Store(obs, -1, -1.0, r).ok());
  EXPECT_FALSE(learner->Store(nn::Vector::Zero(kObs + 1), 0, -1.0, r).ok());
  EXPECT_FALSE(learner->Store(obs, 0, -1.0, nn::Vector::Ones(kK - 1)).ok());
  nn::Vector nan_r = r;
  nan_r[1] = std::nan("");
  EXPECT_FALSE(learner->Store(obs, 0, -1.0, nan_r).ok());
  EXPECT_EQ(learner->num_steps(), 1);
}

TEST(UavLearnerTest, RewardStatsAndEq17Normalisation) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  Fill(&*learner, 30, 11);
  const nn::Matrix raw = learner->buffer().Rewards();
  const align::RewardStats local = learner->LocalRewardStats();
  EXPECT_EQ(local.count(), 30);
  for (int k = 0; k < kK; ++k) {
    EXPECT_NEAR(local.Mean()[k], raw.col(k).mean(), kSameSumsTol);
  }
  // Global statistics with a known mean and population std: mu = 1, nu = 2 for every objective
  // (two samples -1 and 3).
  align::RewardStats global(kK);
  Eigen::MatrixXd two(2, kK);
  two.row(0).setConstant(-1.0);
  two.row(1).setConstant(3.0);
  ASSERT_TRUE(global.Update(two).ok());
  auto z = learner->NormalisedRewards(global);
  ASSERT_TRUE(z.ok()) << z.status();
  ASSERT_EQ(z->rows(), 30);
  ASSERT_EQ(z->cols(), kK);
  for (int t = 0; t < 30; ++t)
    for (int k = 0; k < kK; ++k)
      EXPECT_NEAR((*z)(t, k), (raw(t, k) - 1.0) / (2.0 + 1e-8), kSameSumsTol);  // eq. 17
  EXPECT_EQ(learner->NormalisedRewards(align::RewardStats(kK)).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(learner->NormalisedRewards(align::RewardStats(3)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(UavLearnerTest, WeightedSumEqualsScalarisedGradientWithoutNormalisation) {
  // Without minibatch normalisation and with no sample clipped the PPO loss is linear in A, so
  // sum_k w_k g_k (vector advantages, plain sum) == g(sum_k w_k A_k) (scalarised). (Clipping
  // depends on the sign of A, so the identity needs every ratio inside the clip range.)
  const nn::Vector actor = InitialActor();
  auto vec = UavLearner::Create(1, SmallOptions(), Method("scfl_no_local_moo"), actor);
  auto sca = UavLearner::Create(1, SmallOptions(), Method("fed_mappo"), actor);
  ASSERT_TRUE(vec.ok() && sca.ok());
  Fill(&*vec, 40, 5);
  Fill(&*sca, 40, 5);
  // Move the actor so that the ratios are not all 1 (but stay well inside the clip range).
  nn::Vector moved = actor;
  Rng jitter(9);
  for (int j = 0; j < moved.size(); ++j) moved[j] += 0.01 * jitter.Normal();
  ASSERT_TRUE(vec->SetActor(moved).ok());
  ASSERT_TRUE(sca->SetActor(moved).ok());
  UpdateOptions o;
  o.weights = Weights();
  o.normalize_advantages = false;
  o.clip_epsilon = 0.5;
  const nn::Matrix adv = RandomAdvantages(40, 21);
  Rng r1(1), r2(1);
  auto gv = vec->ComputeUpdate(adv, {}, o, r1);
  auto gs = sca->ComputeUpdate(adv, {}, o, r2);
  ASSERT_TRUE(gv.ok() && gs.ok()) << gv.status() << gs.status();
  ASSERT_EQ(gs->diagnostics.clip_fraction, 0.0);
  EXPECT_GT(gs->diagnostics.approx_kl, 0.0);  // the ratios really moved
  EXPECT_EQ(gv->diagnostics.conflicts_resolved, 0);  // scfl_no_local_moo never projects
  EXPECT_EQ(gv->diagnostics.objective_grad_norms.size(), kK);
  EXPECT_EQ(gs->diagnostics.objective_grad_norms.size(), 1);
  ASSERT_EQ(gv->upload.g.size(), gs->upload.g.size());
  EXPECT_LT((gv->upload.g - gs->upload.g).norm(), kSameSumsTol * (1.0 + gs->upload.g.norm()));
  EXPECT_GT(gs->upload.g.norm(), 1e-6);
  EXPECT_EQ(gv->upload.client_id, 1);
  EXPECT_EQ(gv->upload.num_samples, 40);
}

TEST(UavLearnerTest, PairwiseProjectionResolvesOpposedObjectives) {
  auto learner = UavLearner::Create(2, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  Fill(&*learner, 32, 8);
  nn::Matrix adv = RandomAdvantages(32, 4);
  adv.col(3) = -adv.col(0);  // objectives 0 and 3 pull in exactly opposite directions
  UpdateOptions o;
  o.weights = Weights();
  o.entropy_coef = 0.0;
  Rng rng(2);
  auto u = learner->ComputeUpdate(adv, {}, o, rng);
  ASSERT_TRUE(u.ok()) << u.status();
  EXPECT_GE(u->diagnostics.conflicting_pairs, 1);
  EXPECT_GE(u->diagnostics.conflicts_resolved, 1);
  // Compare with Stage 1 applied by hand to the objective-wise gradients, same rng stream.
  rl::PpoMinibatch mb = *learner->buffer().Minibatch(
      [] { std::vector<int> i(32); for (int t = 0; t < 32; ++t) i[t] = t; return i; }(), adv);
  rl::PpoOptions ppo;
  ppo.entropy_coef = 0.0;
  auto g = rl::ObjectiveWiseGradients(learner->actor(), mb, Weights(), ppo);
  ASSERT_TRUE(g.ok());
  Rng same(2);
  auto stage1 = align::ResolveConflicts(g->objective_grads, same);
  ASSERT_TRUE(stage1.ok());
  EXPECT_LT((u->upload.g - stage1->g).norm(), kSameSumsTol * (1.0 + stage1->g.norm()));
  EXPECT_NEAR(u->diagnostics.grad_norm, u->upload.g.norm(), 1e-12);
  // The projected sum differs from the plain weighted sum.
  EXPECT_GT((stage1->g - g->objective_grads.rowwise().sum()).norm(), 1e-9);
}

TEST(UavLearnerTest, EntropyGradientIsAddedOnce) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  Fill(&*learner, 16, 3);
  const nn::Matrix adv = RandomAdvantages(16, 6);
  UpdateOptions o;
  o.weights = Weights();
  o.entropy_coef = 0.0;
  Rng r1(5), r2(5);
  auto without = learner->ComputeUpdate(adv, {}, o, r1);
  o.entropy_coef = 0.05;
  auto with = learner->ComputeUpdate(adv, {}, o, r2);
  ASSERT_TRUE(without.ok() && with.ok());
  rl::PpoMinibatch mb = *learner->buffer().Minibatch(
      [] { std::vector<int> i(16); for (int t = 0; t < 16; ++t) i[t] = t; return i; }(), adv);
  rl::PpoOptions ppo;
  ppo.entropy_coef = 0.05;
  auto g = rl::ObjectiveWiseGradients(learner->actor(), mb, Weights(), ppo);
  ASSERT_TRUE(g.ok());
  EXPECT_GT(g->entropy_grad.norm(), 1e-8);
  EXPECT_LT((with->upload.g - without->upload.g - g->entropy_grad).norm(),
            kSameSumsTol * (1.0 + with->upload.g.norm()));
}

TEST(UavLearnerTest, ComputeUpdateRefusesBadInputs) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor());
  ASSERT_TRUE(learner.ok());
  UpdateOptions o;
  o.weights = Weights();
  Rng rng(1);
  EXPECT_EQ(learner->ComputeUpdate(RandomAdvantages(1, 1), {}, o, rng).status().code(),
            absl::StatusCode::kFailedPrecondition);  // nothing stored yet
  Fill(&*learner, 10, 1);
  auto shape = learner->ComputeUpdate(RandomAdvantages(9, 1), {}, o, rng);
  ASSERT_FALSE(shape.ok());
  EXPECT_THAT(shape.status().message(), HasSubstr("advantages"));
  nn::Matrix nan = RandomAdvantages(10, 1);
  nan(3, 2) = std::nan("");
  EXPECT_THAT(learner->ComputeUpdate(nan, {}, o, rng).status().message(), HasSubstr("advantages"));
  EXPECT_THAT(learner->ComputeUpdate(RandomAdvantages(10, 1), {0, 10}, o, rng).status().message(),
              HasSubstr("minibatch"));
  UpdateOptions bad_w = o;
  bad_w.weights = nn::Vector::Ones(3);
  EXPECT_THAT(learner->ComputeUpdate(RandomAdvantages(10, 1), {}, bad_w, rng).status().message(),
              HasSubstr("weights"));
  UpdateOptions bad_clip = o;
  bad_clip.clip_epsilon = 1.5;
  EXPECT_THAT(
      learner->ComputeUpdate(RandomAdvantages(10, 1), {}, bad_clip, rng).status().message(),
      HasSubstr("clip_epsilon"));
  auto sub = learner->ComputeUpdate(RandomAdvantages(10, 1), {1, 4, 7}, o, rng);
  ASSERT_TRUE(sub.ok());
  EXPECT_EQ(sub->upload.num_samples, 3);
}

TEST(UavLearnerTest, FisherIsTheMeanSquaredLogProbGradient) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("fed_mappo_ewc"), InitialActor());
  ASSERT_TRUE(learner.ok());
  EXPECT_EQ(learner->FisherContribution().status().code(), absl::StatusCode::kFailedPrecondition);
  Fill(&*learner, 70, 12);  // more than one chunk of 64
  auto fisher = learner->FisherContribution();
  ASSERT_TRUE(fisher.ok()) << fisher.status();
  EXPECT_EQ(fisher->count(), 70);
  // Reference: one Backward per sample with dy = d log pi(a|o) / d logits.
  const nn::Mlp& actor = learner->actor();
  nn::Vector sum_sq = nn::Vector::Zero(actor.num_params());
  const nn::Matrix obs = learner->buffer().Observations();
  for (int t = 0; t < 70; ++t) {
    nn::MlpCache cache;
    const nn::Matrix logits = actor.Forward(obs.col(t), &cache);
    const nn::Matrix dy = nn::DLogProbDLogits(logits, {learner->buffer().actions()[t]});
    nn::Vector g = nn::Vector::Zero(actor.num_params());
    actor.Backward(cache, dy, &g);
    sum_sq += g.cwiseProduct(g);
  }
  const nn::Vector expected = sum_sq / 70.0;
  auto mean = fisher->Mean();
  ASSERT_TRUE(mean.ok());
  EXPECT_LT((*mean - expected).norm(), kSameSumsTol * (1.0 + expected.norm()));
  EXPECT_GT(expected.norm(), 1e-6);
}

TEST(UavLearnerTest, SaveRestoreRoundTripsBitExactly) {
  auto a = UavLearner::Create(3, SmallOptions(), Method("scfl"), InitialActor(1));
  auto b = UavLearner::Create(3, SmallOptions(), Method("scfl"), InitialActor(2));
  ASSERT_TRUE(a.ok() && b.ok());
  Fill(&*a, 25, 4);
  ASSERT_TRUE(a->Store(nn::Vector::Constant(kObs, -0.0), 6, -1.5, nn::Vector::Constant(kK, 1e-300),
                       true)
                  .ok());
  const std::string saved = a->Save();
  ASSERT_TRUE(b->Restore(saved).ok());
  EXPECT_TRUE(b->Save() == saved);
  EXPECT_EQ(b->num_steps(), 26);
  EXPECT_TRUE(b->buffer().dones().back());
  // The restored learner computes the identical update.
  UpdateOptions o;
  o.weights = Weights();
  Rng r1(8), r2(8);
  const nn::Matrix adv = RandomAdvantages(26, 2);
  auto ua = a->ComputeUpdate(adv, {}, o, r1);
  auto ub = b->ComputeUpdate(adv, {}, o, r2);
  ASSERT_TRUE(ua.ok() && ub.ok());
  EXPECT_TRUE(ua->upload.g == ub->upload.g);
  // Mismatching or damaged checkpoints are refused and change nothing.
  auto other_id = UavLearner::Create(4, SmallOptions(), Method("scfl"), InitialActor(2));
  ASSERT_TRUE(other_id.ok());
  const std::string before = other_id->Save();
  EXPECT_FALSE(other_id->Restore(saved).ok());
  EXPECT_FALSE(other_id->Restore(saved.substr(0, saved.size() / 2)).ok());
  EXPECT_FALSE(other_id->Restore("garbage").ok());
  EXPECT_TRUE(other_id->Save() == before);
}

TEST(UavLearnerTest, SetActorAndClearInterval) {
  auto learner = UavLearner::Create(0, SmallOptions(), Method("scfl"), InitialActor(1));
  ASSERT_TRUE(learner.ok());
  const nn::Vector p2 = InitialActor(2);
  ASSERT_TRUE(learner->SetActor(p2).ok());
  EXPECT_TRUE(learner->actor().params() == p2);
  auto bad = learner->SetActor(nn::Vector::Zero(p2.size() - 1));
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.message(), HasSubstr("params"));
  EXPECT_TRUE(learner->actor().params() == p2);
  Fill(&*learner, 5, 1);
  learner->ClearInterval();
  EXPECT_EQ(learner->num_steps(), 0);
  EXPECT_EQ(learner->LocalRewardStats().count(), 0);
}

}  // namespace
}  // namespace scfl::experiment
