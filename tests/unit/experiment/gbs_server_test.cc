#include "core/experiment/gbs_server.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "core/align/cosine_aggregation.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"
#include "core/experiment/uav_learner.h"
#include "core/rl/gae.h"
#include "tests/unit/tolerance.h"

namespace scfl::experiment {
namespace {

// Stage 2's normalised weights: exact to 1e-12 with double networks; in float32 they are float
// cosines and a float division (a few eps of O(1) values), so 1e-7.
constexpr double kWeightTol = testing::Tol(1e-12, 1e-7);

using ::testing::HasSubstr;

constexpr int kN = 2;
constexpr int kK = 5;
constexpr int kInterval = 10;

env::SwarmConfig TinyConfig() {
  env::SwarmConfig c;
  c.num_uavs = kN;
  c.initial_xy = {{600, 700}, {1400, 1300}};
  c.horizon = 20;
  return c;
}

nn::Vector Weights() {
  nn::Vector w(kK);
  w << 0.2, 0.3, 0.8, 1.2, 0.8;
  return w;
}

// A tiny G-MAPPO system: 2 UAVs, 10 users, horizon 20, interval 10, small networks.
class TinySystem {
 public:
  explicit TinySystem(const char* method, uint64_t seed = 1)
      : env_(TinyConfig()), method_(*FindMethod(method)), rng_(Rng::Stream(seed, "agents")) {
    GbsServerOptions o;
    o.num_agents = kN;
    o.obs_dim = env_.obs_dim();
    o.state_dim = env_.state_dim();
    o.actor_hidden = {32, 32};
    o.critic_hidden = {32, 32};
    o.critic_epochs = 3;
    o.critic_minibatch = 8;
    o.seed = seed;
    server_options_ = o;
    auto server = GbsServer::Create(o, method_);
    EXPECT_TRUE(server.ok()) << server.status();
    server_.emplace(std::move(*server));
    UavLearnerOptions lo;
    lo.obs_dim = env_.obs_dim();
    lo.actor_hidden = {32, 32};
    for (int i = 0; i < kN; ++i) {
      auto l = UavLearner::Create(i, lo, method_, server_->actor_params());
      EXPECT_TRUE(l.ok()) << l.status();
      learners_.push_back(std::move(*l));
    }
    EXPECT_TRUE(env_.Reset(env::EpisodeSeed(seed, 0), env::UrbanPhase(10, 1)).ok());
  }

  // Steps the env kInterval times; returns the T + 1 global states.
  nn::Matrix RunInterval() {
    nn::Matrix states(env_.state_dim(), kInterval + 1);
    states.col(0) = env_.last().state.cast<nn::Scalar>();
    for (int t = 0; t < kInterval; ++t) {
      const nn::Matrix obs = env_.last().observations.cast<nn::Scalar>();
      std::vector<int> actions(kN);
      std::vector<Action> acts(kN);
      for (int i = 0; i < kN; ++i) {
        acts[i] = *learners_[i].Act(obs.col(i), false, rng_);
        actions[i] = acts[i].action;
      }
      auto step = env_.Step(actions);
      EXPECT_TRUE(step.ok()) << step.status();
      for (int i = 0; i < kN; ++i) {
        EXPECT_TRUE(learners_[i]
                        .Store(obs.col(i), acts[i].action, acts[i].log_prob,
                               (*step)->rewards.col(i).cast<nn::Scalar>(), (*step)->done)
                        .ok());
      }
      states.col(t + 1) = (*step)->state.cast<nn::Scalar>();
    }
    return states;
  }

  // The aggregation boundary: stats, normalised rewards, advantages.
  AdvantageSummary Boundary(const nn::Matrix& states) {
    std::vector<align::RewardStats> local;
    for (const UavLearner& l : learners_) local.push_back(l.LocalRewardStats());
    auto global = server_->MergeStats(local);
    EXPECT_TRUE(global.ok()) << global.status();
    std::vector<nn::Matrix> rewards;
    for (const UavLearner& l : learners_) rewards.push_back(*l.NormalisedRewards(*global));
    auto adv = server_->ComputeAdvantages(states, rewards, false);
    EXPECT_TRUE(adv.ok()) << adv.status();
    return *adv;
  }

  std::vector<LearnerUpdate> Updates(const AdvantageSummary& adv) {
    UpdateOptions o;
    o.weights = Weights();
    std::vector<LearnerUpdate> out;
    for (int i = 0; i < kN; ++i) {
      auto u = learners_[i].ComputeUpdate(adv.advantages[i], {}, o, rng_);
      EXPECT_TRUE(u.ok()) << u.status();
      out.push_back(*u);
    }
    return out;
  }

  RoundResult Round(const std::vector<LearnerUpdate>& ups) {
    std::vector<align::ClientUpdate> uploads;
    std::vector<LocalDiagnostics> diags;
    for (const LearnerUpdate& u : ups) {
      uploads.push_back(u.upload);
      diags.push_back(u.diagnostics);
    }
    auto r = server_->ApplyRound(uploads, diags);
    EXPECT_TRUE(r.ok()) << r.status();
    for (UavLearner& l : learners_) EXPECT_TRUE(l.SetActor(r->actor_params).ok());
    return *r;
  }

  void ClearIntervals() {
    for (UavLearner& l : learners_) l.ClearInterval();
  }

  env::SwarmEnv env_;
  MethodSpec method_;
  Rng rng_;
  GbsServerOptions server_options_;
  std::optional<GbsServer> server_;
  std::vector<UavLearner> learners_;
};

void ExpectAnchorsRespected(const RoundSummary& s) {
  ASSERT_EQ(s.anchor_dot_after.size(), s.anchor_norms.size());
  for (size_t j = 0; j < s.anchor_dot_after.size(); ++j) {
    // float32: a . u of the projected update is a float dot product (eps 6e-8 per term of
    // sum |a_i u_i| <= |a||u|); measured ~2e-9 |a||u|, held to 1e-6.
    EXPECT_GE(s.anchor_dot_after[j],
              -testing::Tol(1e-9, 1e-6) * s.anchor_norms[j] * s.update_norm_after) << j;
  }
}

TEST(GbsServerTest, FullRoundOnATinyEnv) {
  TinySystem sys("scfl");
  const nn::Matrix states = sys.RunInterval();
  for (const UavLearner& l : sys.learners_) EXPECT_EQ(l.num_steps(), kInterval);

  // Merged statistics == one pass over all clients' raw rewards.
  nn::Matrix all(kN * kInterval, kK);
  for (int i = 0; i < kN; ++i) all.middleRows(i * kInterval, kInterval) = sys.learners_[i].buffer().Rewards();
  const Eigen::MatrixXd all_d = all.cast<double>();
  align::RewardStats one_pass(kK);
  ASSERT_TRUE(one_pass.Update(all_d).ok());

  // Expected advantages: GAE with the critic's values BEFORE the fit.
  std::vector<nn::Matrix> expected_adv;
  const nn::Mlp critic_before = sys.server_->critic();

  std::vector<align::RewardStats> local;
  for (const UavLearner& l : sys.learners_) local.push_back(l.LocalRewardStats());
  auto global = sys.server_->MergeStats(local);
  ASSERT_TRUE(global.ok());
  EXPECT_EQ(global->count(), one_pass.count());
  for (int k = 0; k < kK; ++k) {
    EXPECT_NEAR(global->Mean()[k], one_pass.Mean()[k], 1e-12 * (1 + std::abs(one_pass.Mean()[k])));
    EXPECT_NEAR(global->M2()[k], one_pass.M2()[k], 1e-10 * (1 + one_pass.M2()[k]));
  }
  std::vector<nn::Matrix> rewards;
  for (int i = 0; i < kN; ++i) {
    rewards.push_back(*sys.learners_[i].NormalisedRewards(*global));
    nn::Matrix x = nn::Matrix::Zero(states.rows() + kN, states.cols());
    x.topRows(states.rows()) = states;
    x.row(states.rows() + i).setOnes();
    const nn::Matrix values = critic_before.Forward(x).transpose();
    expected_adv.push_back(
        rl::VectorGae(rewards[i], values, std::vector<bool>(kInterval, false))->advantages);
  }
  auto adv = sys.server_->ComputeAdvantages(states, rewards, false);
  ASSERT_TRUE(adv.ok()) << adv.status();
  ASSERT_EQ(adv->advantages.size(), static_cast<size_t>(kN));
  for (int i = 0; i < kN; ++i) {
    ASSERT_EQ(adv->advantages[i].rows(), kInterval);
    ASSERT_EQ(adv->advantages[i].cols(), kK);
    EXPECT_TRUE(adv->advantages[i].allFinite());
    EXPECT_LT((adv->advantages[i] - expected_adv[i]).norm(), 1e-12 * (1 + expected_adv[i].norm()));
  }
  EXPECT_GT(adv->critic_steps, 0);
  EXPECT_FALSE(sys.server_->critic().params() == critic_before.params());

  const nn::Vector before = sys.server_->actor_params();
  const std::vector<LearnerUpdate> ups = sys.Updates(*adv);
  for (const LearnerUpdate& u : ups) {
    EXPECT_TRUE(u.upload.g.allFinite());
    EXPECT_GT(u.upload.g.norm(), 0.0);
  }
  const RoundResult r = sys.Round(ups);
  EXPECT_TRUE(r.actor_params.allFinite());
  EXPECT_GT((r.actor_params - before).norm(), 0.0);
  EXPECT_TRUE(sys.server_->actor_params() == r.actor_params);
  EXPECT_EQ(r.summary.client_ids, (std::vector<int>{0, 1}));
  EXPECT_EQ(r.summary.weights.size(), 2u);
  EXPECT_NEAR(r.summary.weights[0] + r.summary.weights[1], 1.0, kWeightTol);
  EXPECT_EQ(r.summary.cosines.size(), 2u);
  EXPECT_EQ(r.summary.conflicts_resolved.size(), 2u);
  // The learners' diagnostics, per client in id order, are the ones given.
  ASSERT_EQ(r.summary.entropies.size(), 2u);
  ASSERT_EQ(r.summary.approx_kls.size(), 2u);
  ASSERT_EQ(r.summary.clip_fractions.size(), 2u);
  ASSERT_EQ(r.summary.objective_grad_norms.size(), 2u);
  for (int i = 0; i < kN; ++i) {
    const LocalDiagnostics& d = ups[i].diagnostics;
    ASSERT_EQ(d.client_id, i);
    EXPECT_EQ(r.summary.conflicting_pairs[i], d.conflicting_pairs) << i;
    EXPECT_EQ(r.summary.conflicts_resolved[i], d.conflicts_resolved) << i;
    EXPECT_EQ(r.summary.entropies[i], d.entropy) << i;
    EXPECT_GT(r.summary.entropies[i], 0.0) << i;
    EXPECT_EQ(r.summary.approx_kls[i], d.approx_kl) << i;
    EXPECT_EQ(r.summary.clip_fractions[i], d.clip_fraction) << i;
    EXPECT_EQ(r.summary.objective_grad_norms[i],
              std::vector<double>(d.objective_grad_norms.begin(), d.objective_grad_norms.end()))
        << i;
    EXPECT_EQ(r.summary.objective_grad_norms[i].size(), static_cast<size_t>(kK)) << i;  // scfl: K
  }
  // The critic's explained variance: one per head, at most 1.
  ASSERT_EQ(adv->explained_variance.size(), kK);
  for (int k = 0; k < kK; ++k) EXPECT_LE(adv->explained_variance[k], 1.0) << k;
  EXPECT_TRUE(r.summary.anchor_dot_after.empty());  // no anchor yet
  // Adam's first step has |dtheta_j| = lr for every j with g_j != 0.
  // (float32: plus the rounding of theta + dtheta, eps x max |theta|.)
  const double rounding = testing::kFloat32 ? 1.2e-7 * before.cwiseAbs().maxCoeff() : 0.0;
  EXPECT_LE((r.actor_params - before).cwiseAbs().maxCoeff(), 1e-4 * (1 + 1e-9) + rounding);

  // Task end: the anchor is the mean g_agg of this interval's round(s).
  auto end = sys.server_->EndTask("urban");
  ASSERT_TRUE(end.ok()) << end.status();
  EXPECT_TRUE(end->anchor_stored);
  EXPECT_EQ(end->anchor_rounds, 1);
  EXPECT_EQ(sys.server_->anchors().size(), 1);
  EXPECT_NEAR(end->anchor_norm, r.summary.g_agg_norm, 1e-6 * r.summary.g_agg_norm);

  // Next interval with Stage 3 active: every anchor . applied update >= -1e-9 |a||u|.
  sys.ClearIntervals();
  const nn::Matrix states2 = sys.RunInterval();
  const AdvantageSummary adv2 = sys.Boundary(states2);
  for (int epoch = 0; epoch < 3; ++epoch) {
    const RoundResult r2 = sys.Round(sys.Updates(adv2));
    ASSERT_EQ(r2.summary.anchor_dot_after.size(), 1u);
    ExpectAnchorsRespected(r2.summary);
  }
  // A round that opposes the anchor is projected, and the projected update respects it.
  std::vector<align::ClientUpdate> against(kN);
  const nn::Vector a = sys.server_->anchors().AsMatrix().col(0);
  for (int i = 0; i < kN; ++i) {
    against[i].client_id = i;
    against[i].g = -a + 0.1 * (i + 1) * nn::Vector::Ones(a.size()) * (a.norm() / std::sqrt(a.size()));
  }
  auto r3 = sys.server_->ApplyRound(against);
  ASSERT_TRUE(r3.ok()) << r3.status();
  EXPECT_LT(r3->summary.anchor_dot_before[0], 0.0);
  EXPECT_GE(r3->summary.num_projections, 1);
  ExpectAnchorsRespected(r3->summary);
  EXPECT_TRUE(r3->summary.conflicts_resolved.empty());  // no diagnostics given
  EXPECT_TRUE(r3->summary.entropies.empty());
  EXPECT_TRUE(r3->summary.approx_kls.empty());
  EXPECT_TRUE(r3->summary.clip_fractions.empty());
  EXPECT_TRUE(r3->summary.objective_grad_norms.empty());
}

TEST(GbsServerTest, CriticFitLowersTheValueLoss) {
  TinySystem sys("scfl");
  const nn::Matrix states = sys.RunInterval();
  std::vector<align::RewardStats> local;
  for (const UavLearner& l : sys.learners_) local.push_back(l.LocalRewardStats());
  const align::RewardStats global = *sys.server_->MergeStats(local);
  std::vector<nn::Matrix> rewards;
  for (const UavLearner& l : sys.learners_) rewards.push_back(*l.NormalisedRewards(global));
  // Fitting the same interval repeatedly: the loss after each fit is below the loss before it.
  for (int rep = 0; rep < 3; ++rep) {
    auto adv = sys.server_->ComputeAdvantages(states, rewards, true);
    ASSERT_TRUE(adv.ok());
    EXPECT_LT(adv->value_loss_after, adv->value_loss_before) << rep;
  }
}

// Two clients with different directions: cosine weights are unequal, FedAvg's are 1/2.
std::vector<align::ClientUpdate> TwoClients(Eigen::Index p) {
  Rng rng(44);
  std::vector<align::ClientUpdate> u(2);
  u[0].client_id = 1;
  u[1].client_id = 0;
  u[0].g = nn::Vector(p);
  u[1].g = nn::Vector(p);
  for (Eigen::Index j = 0; j < p; ++j) {
    const double shared = rng.Normal();
    u[0].g[j] = shared + 0.2 * rng.Normal();
    u[1].g[j] = 0.3 * shared + 2.0 * rng.Normal();
  }
  return u;
}

TEST(GbsServerTest, StageChoicesChangeBehaviour) {
  TinySystem scfl("scfl", 3), no_spatial("scfl_no_spatial", 3);
  ASSERT_TRUE(scfl.server_->actor_params() == no_spatial.server_->actor_params());
  const auto ups = TwoClients(scfl.server_->actor_params().size());
  auto a = scfl.server_->ApplyRound(ups);
  auto b = no_spatial.server_->ApplyRound(ups);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->summary.client_ids, (std::vector<int>{0, 1}));  // sorted by id
  EXPECT_GT(std::abs(a->summary.weights[0] - a->summary.weights[1]), 0.05);
  EXPECT_DOUBLE_EQ(b->summary.weights[0], 0.5);
  EXPECT_DOUBLE_EQ(b->summary.weights[1], 0.5);
  EXPECT_TRUE(b->summary.cosines.empty());
  EXPECT_FALSE(a->actor_params == b->actor_params);
  // The cosine weights are eqs. 19-21 on the clients in id order.
  const nn::Vector g_avg = 0.5 * (ups[0].g + ups[1].g);                        // eq. 19
  const double w0 = std::max<double>(0.01, align::Cosine(ups[1].g, g_avg));   // eq. 20, id 0
  const double w1 = std::max<double>(0.01, align::Cosine(ups[0].g, g_avg));   // id 1
  EXPECT_NEAR(a->summary.weights[0], w0 / (w0 + w1), kWeightTol);             // eq. 21
  EXPECT_NEAR(a->summary.weights[1], w1 / (w0 + w1), kWeightTol);

  // scfl_no_local_moo never projects locally; scfl does on the same interval.
  TinySystem moo("scfl", 5), no_moo("scfl_no_local_moo", 5);
  int resolved_moo = 0, resolved_no_moo = 0, pairs_no_moo = 0;
  for (int interval = 0; interval < 2; ++interval) {
    const auto adv_moo = moo.Boundary(moo.RunInterval());
    const auto adv_no = no_moo.Boundary(no_moo.RunInterval());
    const RoundResult rm = moo.Round(moo.Updates(adv_moo));
    const RoundResult rn = no_moo.Round(no_moo.Updates(adv_no));
    for (int i = 0; i < kN; ++i) {
      resolved_moo += rm.summary.conflicts_resolved[i];
      resolved_no_moo += rn.summary.conflicts_resolved[i];
      pairs_no_moo += rn.summary.conflicting_pairs[i];
    }
    moo.ClearIntervals();
    no_moo.ClearIntervals();
  }
  EXPECT_EQ(resolved_no_moo, 0);
  EXPECT_GT(pairs_no_moo, 0);  // there were conflicts to resolve
  EXPECT_GT(resolved_moo, 0);
}

// Stage 3 beyond the paper: scfl_soft takes a fraction soft_beta of the projection (one anchor:
// a . u_after = (1 - beta) a . u_before), scfl_exact satisfies the constraint like the paper's
// sequential scheme (a . u_after = 0 for an opposing update).
TEST(GbsServerTest, SoftAndExactStage3FollowTheirStrength) {
  struct Case {
    const char* method;
    double beta;
    double kept;  // expected a . u_after / a . u_before
  };
  for (const Case c : {Case{"scfl_soft", 0.0, 1.0}, Case{"scfl_soft", 0.5, 0.5},
                       Case{"scfl_soft", 1.0, 0.0}, Case{"scfl_exact", 0.5, 0.0}}) {
    SCOPED_TRACE(absl::StrCat(c.method, " beta ", c.beta));
    TinySystem sys(c.method, 3);
    GbsServerOptions o = sys.server_options_;
    o.soft_beta = c.beta;
    auto server = GbsServer::Create(o, *FindMethod(c.method));
    ASSERT_TRUE(server.ok()) << server.status();
    ASSERT_TRUE(server->ApplyRound(TwoClients(server->actor_params().size())).ok());
    ASSERT_TRUE(server->EndTask("urban").ok());
    const nn::Vector a = server->anchors().AsMatrix().col(0);
    std::vector<align::ClientUpdate> against(kN);
    for (int i = 0; i < kN; ++i) {
      against[i].client_id = i;
      against[i].g = -a + 0.1 * (i + 1) * nn::Vector::Ones(a.size()) * (a.norm() / std::sqrt(a.size()));
    }
    auto r = server->ApplyRound(against);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ(r->summary.anchor_dot_before.size(), 1u);
    const double before = r->summary.anchor_dot_before[0];
    ASSERT_LT(before, 0.0);  // the round opposes the anchor
    EXPECT_NEAR(r->summary.anchor_dot_after[0], c.kept * before, 1e-6 * std::abs(before));
  }
  GbsServerOptions bad = TinySystem("scfl_soft").server_options_;
  bad.soft_beta = 1.5;
  EXPECT_FALSE(GbsServer::Create(bad, *FindMethod("scfl_soft")).ok());
}

TEST(GbsServerTest, RoundSummaryCarriesTheDiagnosticsInIdOrder) {
  TinySystem sys("scfl");
  const auto ups = TwoClients(sys.server_->actor_params().size());  // ids 1, 0
  std::vector<LocalDiagnostics> diags(2);
  for (int j = 0; j < 2; ++j) {
    LocalDiagnostics& d = diags[j];
    d.client_id = ups[j].client_id;
    d.conflicting_pairs = 3 + j;
    d.conflicts_resolved = 1 + j;
    d.entropy = 1.5 + 0.25 * j;
    d.approx_kl = 1e-3 * (j + 1);
    d.clip_fraction = 0.125 * (j + 1);
    d.objective_grad_norms = Eigen::VectorXd::Constant(j == 0 ? kK : 1, 0.5 + j);
  }
  auto r = sys.server_->ApplyRound(ups, diags);
  ASSERT_TRUE(r.ok()) << r.status();
  const RoundSummary& s = r->summary;
  EXPECT_EQ(s.client_ids, (std::vector<int>{0, 1}));
  // Client 0 is diags[1], client 1 is diags[0].
  EXPECT_EQ(s.conflicting_pairs, (std::vector<int>{4, 3}));
  EXPECT_EQ(s.conflicts_resolved, (std::vector<int>{2, 1}));
  EXPECT_EQ(s.entropies, (std::vector<double>{1.75, 1.5}));
  EXPECT_EQ(s.approx_kls, (std::vector<double>{2e-3, 1e-3}));
  EXPECT_EQ(s.clip_fractions, (std::vector<double>{0.25, 0.125}));
  EXPECT_EQ(s.objective_grad_norms,
            (std::vector<std::vector<double>>{{1.5}, std::vector<double>(kK, 0.5)}));
}

TEST(GbsServerTest, ExplainedVarianceOnHandMadeRows) {
  // K = 5 rows, S = 4 samples; every value is exact in binary.
  nn::Matrix returns(5, 4), values(5, 4);
  returns << 1, 2, 3, 4,   //
      2, 2, 2, 2,          //
      1, 2, 3, 4,          //
      1, 2, 3, 4,          //
      1, -1, 1, -1;
  values << 6, 7, 8, 9,    // returns - 5: a constant residual, everything explained
      0, 1, 5, -3,         // constant returns: Var == 0 -> 0, not a division by 0
      0, 0, 0, 0,          // no better than the mean: residual = returns
      -1, -2, -3, -4,      // residual 2 returns: 1 - 4 = -3
      1, -1, -1, 1;        // residual (0, 0, 2, -2): Var 2 against Var(returns) 1
  const nn::Vector ev = ExplainedVariance(returns, values);
  ASSERT_EQ(ev.size(), 5);
  EXPECT_EQ(ev[0], 1.0);
  EXPECT_EQ(ev[1], 0.0);
  EXPECT_EQ(ev[2], 0.0);
  EXPECT_EQ(ev[3], -3.0);
  EXPECT_EQ(ev[4], -1.0);
  EXPECT_TRUE(ExplainedVariance(nn::Matrix(3, 0), nn::Matrix(3, 0)) == nn::Vector::Zero(3));
}

TEST(GbsServerTest, ComputeAdvantagesReportsTheCriticsExplainedVarianceBeforeTheFit) {
  // gamma = 0: the GAE returns are the rewards themselves, so each head's rewards set its
  // explained variance against the values V of the critic before the fit.
  GbsServerOptions o;
  o.num_agents = 2;
  o.obs_dim = 3;
  o.state_dim = 3;
  o.num_objectives = kK;
  o.actor_hidden = {8};
  o.critic_hidden = {8};
  o.gamma = 0;
  o.critic_minibatch = 4;
  o.seed = 9;
  auto server = GbsServer::Create(o, *FindMethod("scfl"));
  ASSERT_TRUE(server.ok()) << server.status();
  constexpr int kT = 6;
  Rng rng(17);
  nn::Matrix states(o.state_dim, kT + 1);
  for (Eigen::Index j = 0; j < states.size(); ++j) states.data()[j] = rng.Normal();
  std::vector<nn::Matrix> rewards;
  for (int i = 0; i < o.num_agents; ++i) {
    nn::Matrix x = nn::Matrix::Zero(o.state_dim + o.num_agents, kT + 1);
    x.topRows(o.state_dim) = states;
    x.row(o.state_dim + i).setOnes();
    const nn::Matrix v = server->critic().Forward(x).leftCols(kT).transpose();  // T x K
    nn::Matrix r(kT, kK);
    r.col(0) = v.col(0).array() + 1.0;  // the critic is off by a constant: EV 1
    r.col(1).setConstant(0.5);          // constant returns: EV 0
    r.col(2) = 2 * v.col(2);            // residual V against returns 2 V: EV 1 - 1/4
    r.col(3) = -v.col(3);               // residual -2 V against -V: EV 1 - 4
    r.col(4).setZero();                 // EV 0
    rewards.push_back(r);
  }
  auto adv = server->ComputeAdvantages(states, rewards, false);
  ASSERT_TRUE(adv.ok()) << adv.status();
  ASSERT_EQ(adv->explained_variance.size(), kK);
  EXPECT_NEAR(adv->explained_variance[0], 1.0, 1e-9);
  EXPECT_EQ(adv->explained_variance[1], 0.0);
  EXPECT_NEAR(adv->explained_variance[2], 0.75, 1e-9);
  EXPECT_NEAR(adv->explained_variance[3], -3.0, 1e-9);
  EXPECT_EQ(adv->explained_variance[4], 0.0);
  EXPECT_GT(adv->critic_steps, 0);  // the fit ran after the values were taken
}

// Quorum and rejoin: the advantages of the agents present are those the full call gives them
// (values come from the critic before its fit); the fit itself uses their samples only, and the
// full id list is the old call bit for bit. Bad id lists change nothing.
TEST(GbsServerTest, ComputeAdvantagesOverTheAgentsPresent) {
  GbsServerOptions o;
  o.num_agents = 3;
  o.obs_dim = 3;
  o.state_dim = 3;
  o.num_objectives = kK;
  o.actor_hidden = {8};
  o.critic_hidden = {8};
  o.critic_minibatch = 4;
  o.seed = 5;
  auto make = [&] {
    auto s = GbsServer::Create(o, *FindMethod("scfl"));
    EXPECT_TRUE(s.ok()) << s.status();
    return *std::move(s);
  };
  constexpr int kT = 5;
  Rng rng(23);
  nn::Matrix states(o.state_dim, kT + 1);
  for (Eigen::Index j = 0; j < states.size(); ++j) states.data()[j] = rng.Normal();
  std::vector<nn::Matrix> rewards;
  for (int i = 0; i < o.num_agents; ++i) {
    nn::Matrix r(kT, kK);
    for (Eigen::Index j = 0; j < r.size(); ++j) r.data()[j] = rng.Normal();
    rewards.push_back(r);
  }
  GbsServer full = make(), all_ids = make(), subset = make();
  auto a = full.ComputeAdvantages(states, rewards, false);
  auto b = all_ids.ComputeAdvantages(states, {0, 1, 2}, rewards, false);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(full.Save(), all_ids.Save());  // the same fit, bit for bit
  for (int i = 0; i < 3; ++i) EXPECT_EQ(a->advantages[i], b->advantages[i]);
  auto c = subset.ComputeAdvantages(states, {0, 2}, {rewards[0], rewards[2]}, false);
  ASSERT_TRUE(c.ok()) << c.status();
  ASSERT_EQ(c->advantages.size(), 2u);
  EXPECT_EQ(c->advantages[0], a->advantages[0]);
  EXPECT_EQ(c->advantages[1], a->advantages[2]);
  EXPECT_NE(subset.Save(), full.Save());  // fitted on 2 T samples, not 3 T
  EXPECT_EQ(subset.num_intervals(), 1);

  GbsServer fresh = make();
  const std::string before = fresh.Save();
  const struct {
    std::vector<int> ids;
    int rewards;
    const char* message;
  } bad[] = {{{}, 0, "ids is empty"},
             {{1, 0}, 2, "ids[1] = 0"},
             {{0, 0}, 2, "ids[1] = 0"},
             {{0, 3}, 2, "ids[1] = 3"},
             {{-1}, 1, "ids[0] = -1"},
             {{0, 1}, 1, "rewards has 1 agents for 2 ids"}};
  for (const auto& x : bad) {
    std::vector<nn::Matrix> r(rewards.begin(), rewards.begin() + x.rewards);
    auto s = fresh.ComputeAdvantages(states, x.ids, r, false);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << x.message;
    EXPECT_THAT(std::string(s.status().message()), ::testing::HasSubstr(x.message));
  }
  EXPECT_EQ(fresh.Save(), before);
}

TEST(GbsServerTest, MethodsWithoutStage3StoreNoAnchorAndEwcConsolidates) {
  TinySystem no_t("scfl_no_temporal");
  const auto adv = no_t.Boundary(no_t.RunInterval());
  no_t.Round(no_t.Updates(adv));
  auto end = no_t.server_->EndTask("urban");
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(end->anchor_stored);
  EXPECT_TRUE(no_t.server_->anchors().empty());
  EXPECT_FALSE(end->ewc_consolidated);

  TinySystem ewc("fed_mappo_ewc");
  const auto adv_e = ewc.Boundary(ewc.RunInterval());
  const RoundResult r0 = ewc.Round(ewc.Updates(adv_e));
  EXPECT_EQ(r0.summary.ewc_grad_norm, 0.0);  // nothing consolidated yet
  EXPECT_EQ(ewc.server_->EndTask("urban").status().code(), absl::StatusCode::kFailedPrecondition);
  std::vector<align::DiagonalFisher> fishers;
  for (const UavLearner& l : ewc.learners_) fishers.push_back(*l.FisherContribution());
  auto e = ewc.server_->EndTask("urban", fishers);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_TRUE(e->ewc_consolidated);
  EXPECT_FALSE(e->anchor_stored);
  EXPECT_EQ(e->ewc_tasks, 1);
  EXPECT_EQ(e->fisher_samples, kN * kInterval);
  // After a step away from theta*, the penalty and its gradient are positive.
  ewc.Round(ewc.Updates(adv_e));
  const RoundResult r2 = ewc.Round(ewc.Updates(adv_e));
  EXPECT_GT(r2.summary.ewc_penalty, 0.0);
  EXPECT_GT(r2.summary.ewc_grad_norm, 0.0);
}

TEST(GbsServerTest, InvalidInputsAreRefusedAndChangeNothing) {
  TinySystem sys("scfl");
  const nn::Matrix states = sys.RunInterval();
  const AdvantageSummary adv = sys.Boundary(states);
  sys.Round(sys.Updates(adv));
  ASSERT_TRUE(sys.server_->EndTask("urban").ok());
  const std::string saved = sys.server_->Save();
  const Eigen::Index p = sys.server_->actor_params().size();
  auto good = [&] {
    std::vector<align::ClientUpdate> u(2);
    for (int i = 0; i < 2; ++i) {
      u[i].client_id = i;
      u[i].g = nn::Vector::Constant(p, 0.01 * (i + 1));
    }
    return u;
  };
  auto expect_refused = [&](const absl::Status& s, const char* field) {
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
    EXPECT_THAT(s.message(), HasSubstr(field));
    EXPECT_TRUE(sys.server_->Save() == saved) << field;
  };
  auto u = good();
  u[1].g = nn::Vector::Zero(p - 1);
  expect_refused(sys.server_->ApplyRound(u).status(), "updates[1].g");
  u = good();
  u[0].g[5] = std::nan("");
  expect_refused(sys.server_->ApplyRound(u).status(), "NaN");
  u = good();
  u[1].g[0] = INFINITY;
  expect_refused(sys.server_->ApplyRound(u).status(), "updates[1].g");
  u = good();
  u[1].client_id = 7;
  expect_refused(sys.server_->ApplyRound(u).status(), "client_id");
  u = good();
  u[1].client_id = 0;
  expect_refused(sys.server_->ApplyRound(u).status(), "more than once");
  expect_refused(sys.server_->ApplyRound({}).status(), "updates");
  std::vector<LocalDiagnostics> wrong_diag(2);
  wrong_diag[0].client_id = 0;
  wrong_diag[1].client_id = 0;
  expect_refused(sys.server_->ApplyRound(good(), wrong_diag).status(), "diagnostics");

  std::vector<nn::Matrix> rewards(kN, nn::Matrix::Zero(kInterval, kK));
  rewards[1] = nn::Matrix::Zero(kInterval - 1, kK);
  expect_refused(sys.server_->ComputeAdvantages(states, rewards, false).status(), "rewards[1]");
  rewards[1] = nn::Matrix::Zero(kInterval, kK + 1);
  expect_refused(sys.server_->ComputeAdvantages(states, rewards, false).status(), "rewards[1]");
  rewards[1] = nn::Matrix::Zero(kInterval, kK);
  rewards[0](2, 2) = std::nan("");
  expect_refused(sys.server_->ComputeAdvantages(states, rewards, false).status(), "rewards[0]");
  rewards[0].setZero();
  expect_refused(
      sys.server_->ComputeAdvantages(states.topRows(states.rows() - 1), rewards, false).status(),
      "states");
  expect_refused(sys.server_->ComputeAdvantages(states, {rewards[0]}, false).status(), "rewards");
  expect_refused(sys.server_->MergeStats({align::RewardStats(kK), align::RewardStats(3)}).status(),
                 "clients[1]");
  expect_refused(sys.server_->EndTask("").status(), "task");
  // Refused checkpoints change nothing either.
  EXPECT_FALSE(sys.server_->Restore(saved.substr(0, saved.size() - 3)).ok());
  EXPECT_FALSE(sys.server_->Restore("nonsense").ok());
  EXPECT_TRUE(sys.server_->Save() == saved);
  // And the valid call still works afterwards.
  EXPECT_TRUE(sys.server_->ApplyRound(good()).ok());
}

TEST(GbsServerTest, SaveRestoreIsBitExactAndGivesTheIdenticalNextRound) {
  TinySystem sys("scfl", 9);
  const AdvantageSummary adv = sys.Boundary(sys.RunInterval());
  sys.Round(sys.Updates(adv));
  sys.Round(sys.Updates(adv));
  ASSERT_TRUE(sys.server_->EndTask("urban").ok());
  sys.ClearIntervals();
  const nn::Matrix states = sys.RunInterval();
  const std::string saved = sys.server_->Save();

  // A server built with another seed restores to the identical state.
  GbsServerOptions other = sys.server_options_;
  other.seed = 1234;
  auto restored = GbsServer::Create(other, sys.method_);
  ASSERT_TRUE(restored.ok());
  EXPECT_FALSE(restored->Save() == saved);
  ASSERT_TRUE(restored->Restore(saved).ok());
  EXPECT_TRUE(restored->Save() == saved);
  EXPECT_EQ(restored->options().seed, sys.server_options_.seed);
  EXPECT_EQ(restored->anchors().size(), 1);

  // The next interval and round are identical on both.
  std::vector<align::RewardStats> local;
  for (const UavLearner& l : sys.learners_) local.push_back(l.LocalRewardStats());
  auto g1 = sys.server_->MergeStats(local);
  auto g2 = restored->MergeStats(local);
  ASSERT_TRUE(g1.ok() && g2.ok());
  std::vector<nn::Matrix> rewards;
  for (const UavLearner& l : sys.learners_) rewards.push_back(*l.NormalisedRewards(*g1));
  auto a1 = sys.server_->ComputeAdvantages(states, rewards, false);
  auto a2 = restored->ComputeAdvantages(states, rewards, false);
  ASSERT_TRUE(a1.ok() && a2.ok());
  for (int i = 0; i < kN; ++i) EXPECT_TRUE(a1->advantages[i] == a2->advantages[i]);
  UpdateOptions o;
  o.weights = Weights();
  std::vector<align::ClientUpdate> ups;
  for (int i = 0; i < kN; ++i) {
    Rng r(i);
    ups.push_back(sys.learners_[i].ComputeUpdate(a1->advantages[i], {}, o, r)->upload);
  }
  auto r1 = sys.server_->ApplyRound(ups);
  auto r2 = restored->ApplyRound(ups);
  ASSERT_TRUE(r1.ok() && r2.ok());
  EXPECT_TRUE(r1->actor_params == r2->actor_params);
  EXPECT_EQ(r1->summary.weights, r2->summary.weights);
  EXPECT_EQ(r1->summary.anchor_dot_after, r2->summary.anchor_dot_after);
  EXPECT_TRUE(sys.server_->Save() == restored->Save());

  // A checkpoint of another method is refused.
  auto fedavg = GbsServer::Create(sys.server_options_, *FindMethod("fed_mappo"));
  ASSERT_TRUE(fedavg.ok());
  auto s = fedavg->Restore(saved);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr("method"));
}

TEST(GbsServerTest, CreateRefusesNonMappoMethodsAndBadOptions) {
  GbsServerOptions o;
  o.obs_dim = 10;
  o.state_dim = 20;
  EXPECT_FALSE(GbsServer::Create(o, *FindMethod("static_kmeans")).ok());
  o.actor_lr = 0;
  auto s = GbsServer::Create(o, *FindMethod("scfl"));
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.status().message(), HasSubstr("actor_lr"));
}

}  // namespace
}  // namespace scfl::experiment
