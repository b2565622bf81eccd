#include "core/baselines/maddpg.h"

#include <cmath>
#include <string>
#include <vector>

#include "core/align/fedavg.h"
#include "core/nn/categorical.h"
#include "tests/unit/nn/gradient_check.h"
#include "tests/unit/tolerance.h"
#include "gtest/gtest.h"

namespace scfl::baselines {
namespace {

using nn::Matrix;
using nn::Mlp;
using nn::MlpSpec;
using nn::Scalar;
using nn::Vector;
using scfl::testing::Tol;

constexpr int kAgents = 3, kObs = 3, kState = 4, kActions = 4, kBatch = 6;

Matrix RandomMatrix(int rows, int cols, Rng& rng) {
  Matrix m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = rng.Normal();
  }
  return m;
}

MaddpgBatch RandomBatch(Rng& rng) {
  MaddpgBatch batch;
  batch.state = RandomMatrix(kState, kBatch, rng);
  batch.next_state = RandomMatrix(kState, kBatch, rng);
  for (int i = 0; i < kAgents; ++i) {
    batch.obs.push_back(RandomMatrix(kObs, kBatch, rng));
    batch.next_obs.push_back(RandomMatrix(kObs, kBatch, rng));
    std::vector<int> a(kBatch);
    for (int& x : a) x = static_cast<int>(rng.UniformInt(kActions));
    batch.actions.push_back(a);
  }
  batch.reward = RandomMatrix(kBatch, 1, rng);
  batch.done.resize(kBatch);
  for (int b = 0; b < kBatch; ++b) batch.done(b) = b % 3 == 0 ? 1.0 : 0.0;
  return batch;
}

// Networks with non-trivial output gains, so that no gradient is tiny by construction.
Mlp Actor(Rng& rng) {
  return Mlp(MlpSpec{.input = kObs, .hidden = {8, 6}, .output = kActions, .output_gain = 1.0}, rng);
}
Mlp Critic(Rng& rng) {
  return Mlp(MlpSpec{.input = kState + kAgents * kActions, .hidden = {8, 6}, .output = 1}, rng);
}

// Central differences (the shared helper of the learning tests), step 1e-6 in double and
// kFdStep = 3e-3 in float32 (tests/unit/tolerance.h).
constexpr double kStep = scfl::testing::kFloat32 ? scfl::testing::kFdStep : 1e-6;
template <typename F>
Vector NumericalGradient(F f, const Vector& p) {
  return nn::testing::FiniteDifference(f, p, kStep);
}

TEST(MaddpgLossTest, CriticGradientMatchesFiniteDifferences) {
  Rng rng(1);
  const MaddpgBatch batch = RandomBatch(rng);
  Mlp critic = Critic(rng);
  const Mlp target_actor = Actor(rng), target_critic = Critic(rng);
  const Vector y = CriticTargets(target_actor, target_critic, batch, 0.9);
  const LossAndGradient analytic = CriticLoss(critic, batch, y);
  const Vector p0 = critic.params();
  const Vector numeric = NumericalGradient(
      [&](const Vector& p) {
        critic.set_params(p);
        return CriticLoss(critic, batch, y).loss;
      },
      p0);
  ASSERT_GT(analytic.gradient.norm(), 1e-3);
  // float32: 1e-3. The loss (1.18) carries rounding noise of a few eps (eps = 6e-8), so the
  // P = 197 central differences are off by sqrt(P) eps |L| / (h |g|) = 14 * 6e-8 * 1.18 /
  // (3e-3 * 2.0) = 1.7e-4 together, times a few for the forward pass (truncation at this h is
  // 3e-6, seen in double). A lost factor 2 of the squared error, or a sign, is off by O(1).
  EXPECT_LT((analytic.gradient - numeric).norm(), Tol(1e-6, 1e-3) * analytic.gradient.norm());
}

TEST(MaddpgLossTest, ActorGradientMatchesFiniteDifferencesWithFixedGumbelNoise) {
  Rng rng(2);
  const MaddpgBatch batch = RandomBatch(rng);
  Mlp actor = Actor(rng);
  const Mlp critic = Critic(rng);
  const Matrix gumbel = SampleGumbel(kActions, kBatch, rng);
  for (int agent = 0; agent < kAgents; ++agent) {
    const LossAndGradient analytic = ActorLoss(actor, critic, batch, agent, gumbel, 0.7, 0.05);
    const Vector p0 = actor.params();
    const Vector numeric = NumericalGradient(
        [&](const Vector& p) {
          actor.set_params(p);
          return ActorLoss(actor, critic, batch, agent, gumbel, 0.7, 0.05).loss;
        },
        p0);
    actor.set_params(p0);
    ASSERT_GT(analytic.gradient.norm(), 1e-3) << "agent " << agent;
    // float32: 3e-3. As for the critic with P = 114: sqrt(P) eps F / (h |g|), F ~ 0.3 the size of
    // the critic values the loss averages (|L| = 0.30, 0.19, 0.03 over the agents: it cancels)
    // and |g| down to 0.07: 10.7 * 6e-8 * 0.3 / (3e-3 * 0.07) = 9e-4 (truncation: 5e-6, seen in
    // double). A sign or a lost 1 / temperature (0.7) is off by > 0.3.
    EXPECT_LT((analytic.gradient - numeric).norm(), Tol(1e-6, 3e-3) * analytic.gradient.norm())
        << "agent " << agent;
  }
}

// The gradient with respect to the actor logits alone (no logit penalty) is the critic's input
// gradient pushed through the relaxation: checked against finite differences in the logits.
// The largest double below 1 (u = 1 - 2^-53, which Rng::Uniform can return) and a tiny u give
// finite noise in every precision; in float32, u rounded to 1.0f before the logs gave +inf (and a
// NaN relaxed action: Fed-MADDPG failed at episode 87 of paper.yaml).
TEST(MaddpgLossTest, GumbelNoiseIsFiniteAtTheEndsOfTheUnitInterval) {
  const double below_one = std::nextafter(1.0, 0.0);
  EXPECT_TRUE(std::isfinite(GumbelNoise(below_one)));
  EXPECT_NEAR(GumbelNoise(below_one), -std::log(-std::log(below_one)), 1e-5 * 36.74);  // ~ 36.74
  EXPECT_TRUE(std::isfinite(GumbelNoise(0x1.0p-60)));  // ~ -3.74
  EXPECT_NEAR(GumbelNoise(std::exp(-1.0)), 0.0, 1e-6);  // -log(-log e^-1) = 0
}

TEST(MaddpgLossTest, GumbelSoftmaxBackwardMatchesFiniteDifferences) {
  Rng rng(3);
  const Matrix z = RandomMatrix(5, 4, rng), g = SampleGumbel(5, 4, rng), w = RandomMatrix(5, 4, rng);
  const Scalar temperature = 0.6;
  auto loss = [&](const Vector& flat) {
    const Matrix y = GumbelSoftmax(Eigen::Map<const Matrix>(flat.data(), 5, 4), g, temperature);
    return (w.array() * y.array()).sum();  // dL/dy = w
  };
  const Matrix y = GumbelSoftmax(z, g, temperature);
  const Matrix analytic = GumbelSoftmaxBackward(y, w, temperature);
  const Vector numeric = NumericalGradient(loss, Eigen::Map<const Vector>(z.data(), z.size()));
  // float32: 4 sqrt(n) eps S / h (n = 20 logits, eps = 6e-8): each evaluation of the loss rounds
  // to ~4 eps of S = sum |w y| and the central difference divides that by 2 h; the analytic
  // gradient has norm ~0.8, so a lost 1 / temperature (0.6) is off by > 0.3.
  const double s = (w.array() * y.array()).abs().sum();
  EXPECT_LT((Eigen::Map<const Vector>(analytic.data(), analytic.size()) - numeric).norm(),
            Tol(1e-8, 4 * std::sqrt(20.0) * 6e-8 * s / kStep));
  // float32: 8 eps: five probabilities, each exp(.) / sum rounded a few times, and their sum.
  for (int b = 0; b < 4; ++b) EXPECT_NEAR(y.col(b).sum(), 1.0, Tol(1e-12, 8 * 6e-8));
}

TEST(MaddpgLossTest, GumbelMaxSamplesTheSoftmax) {
  Vector z(4);
  z << 0.5, -1.0, 1.5, 0.0;
  const Vector p = (z.array() - z.maxCoeff()).exp() / (z.array() - z.maxCoeff()).exp().sum();
  Rng rng(4);
  constexpr int kDraws = 40000;
  const Matrix g = SampleGumbel(4, kDraws, rng);
  Vector freq = Vector::Zero(4);
  for (int d = 0; d < kDraws; ++d) {
    Eigen::Index best;
    (z + g.col(d)).maxCoeff(&best);
    freq(best) += 1.0 / kDraws;
  }
  for (int a = 0; a < 4; ++a) EXPECT_NEAR(freq(a), p(a), 5 * std::sqrt(p(a) / kDraws));
  // A cold relaxation is the hard one-hot of the Gumbel-max sample: y_best = 1 / (1 + sum of
  // exp(-gap / temperature)) >= 1 - 3 exp(-gap / temperature), gap = margin of the winner.
  const Scalar temperature = 1e-3;
  const Matrix y = GumbelSoftmax(z.replicate(1, 50), g.leftCols(50), temperature);
  for (int d = 0; d < 50; ++d) {
    Vector v = z + g.col(d);
    Eigen::Index best;
    const Scalar top = v.maxCoeff(&best);
    v(best) = -1e300;
    const Scalar gap = top - v.maxCoeff();
    EXPECT_GE(y(best, d), 1.0 - 3.0 * std::exp(-gap / temperature) - 1e-15);
    EXPECT_GT(y(best, d), 0.5);
  }
}

TEST(MaddpgLossTest, CriticTargetsBootstrapFromTheTargetActorsGreedyActions) {
  Rng rng(5);
  const MaddpgBatch batch = RandomBatch(rng);
  const Mlp target_actor = Actor(rng), target_critic = Critic(rng);
  const Scalar gamma = 0.9;
  const Vector y = CriticTargets(target_actor, target_critic, batch, gamma);
  for (int b = 0; b < kBatch; ++b) {
    Vector x = Vector::Zero(kState + kAgents * kActions);
    x.head(kState) = batch.next_state.col(b);
    for (int j = 0; j < kAgents; ++j) {
      const Matrix z = target_actor.Forward(batch.next_obs[j].col(b));
      x(kState + j * kActions + nn::Greedy(z.col(0))) = 1.0;
    }
    const Scalar q_next = target_critic.Forward(x)(0, 0);
    const Scalar expected = batch.reward(b) + gamma * (1.0 - batch.done(b)) * q_next;
    // float32: 1e-6 (16 eps, |y| <= ~3): the targets come from one batched forward pass, the
    // reference from one column at a time, whose sums of <= 16 terms per layer round in another
    // order; bootstrapping from another action or without gamma is off by > 1e-2.
    EXPECT_NEAR(y(b), expected, Tol(1e-12, 1e-6)) << "sample " << b;
    if (batch.done(b) == 1.0) {
      EXPECT_EQ(y(b), batch.reward(b));
    }
  }
}

// ---------------------------------------------------------------------------------------------
// FedMaddpg

FedMaddpgOptions SmallOptions() {
  FedMaddpgOptions o;
  o.num_agents = kAgents;
  o.obs_dim = kObs;
  o.state_dim = kState;
  o.num_actions = kActions;
  o.actor_hidden = {8, 8};
  o.critic_hidden = {8, 8};
  o.batch_size = 5;
  o.replay_capacity = 16;
  o.warmup = 10;
  return o;
}

MaddpgTransition RandomTransition(Rng& rng) {
  MaddpgTransition t;
  t.state = RandomMatrix(kState, 1, rng);
  t.next_state = RandomMatrix(kState, 1, rng);
  t.obs = RandomMatrix(kObs, kAgents, rng);
  t.next_obs = RandomMatrix(kObs, kAgents, rng);
  for (int i = 0; i < kAgents; ++i) t.actions.push_back(static_cast<int>(rng.UniformInt(kActions)));
  t.reward = rng.Normal();
  t.done = rng.Uniform() < 0.2;
  return t;
}

TEST(FedMaddpgTest, RejectsBadOptions) {
  Rng rng(0);
  FedMaddpgOptions o = SmallOptions();
  o.obs_dim = 0;
  EXPECT_FALSE(FedMaddpg::Create(o, rng).ok());
  o = SmallOptions();
  o.tau_polyak = 0.0;
  EXPECT_FALSE(FedMaddpg::Create(o, rng).ok());
  o = SmallOptions();
  o.replay_capacity = o.batch_size - 1;
  EXPECT_FALSE(FedMaddpg::Create(o, rng).ok());
  o = SmallOptions();
  o.temperature = -1.0;
  EXPECT_EQ(Validate(o).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Validate(SmallOptions()).ok());
}

TEST(FedMaddpgTest, ActIsGreedyOrSamplesThePolicy) {
  Rng rng(6);
  FedMaddpgOptions o = SmallOptions();
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, rng);
  ASSERT_TRUE(learner.ok());
  const Matrix obs = 30.0 * RandomMatrix(kObs, kAgents, rng);
  Rng unused(0);
  const Rng before = unused;
  for (int i = 0; i < kAgents; ++i) {
    const Matrix z = learner->actor().Forward(obs.col(i));
    EXPECT_EQ(learner->Act(obs.col(i), false, unused), nn::Greedy(z.col(0)));
  }
  EXPECT_EQ(unused.Next(), Rng(before).Next()) << "greedy acting drew random numbers";

  Rng a(7), b(7);
  std::vector<int> sequential;
  for (int i = 0; i < kAgents; ++i) sequential.push_back(learner->Act(obs.col(i), true, a));
  EXPECT_EQ(learner->ActAll(obs, true, b), sequential);

  const Matrix z = learner->actor().Forward(obs.col(0));
  const Vector p = nn::LogSoftmax(z).col(0).array().exp();
  Vector freq = Vector::Zero(kActions);
  constexpr int kDraws = 20000;
  Rng s(8);
  for (int d = 0; d < kDraws; ++d) freq(learner->Act(obs.col(0), true, s)) += 1.0 / kDraws;
  for (int k = 0; k < kActions; ++k) EXPECT_NEAR(freq(k), p(k), 5 * std::sqrt(p(k) / kDraws) + 1e-4);
}

TEST(FedMaddpgTest, UpdateWaitsForWarmup) {
  Rng rng(9);
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(SmallOptions(), rng);
  ASSERT_TRUE(learner.ok());
  for (int k = 0; k < 9; ++k) ASSERT_TRUE(learner->Store(RandomTransition(rng)).ok());
  const Vector actor = learner->actor().params();
  absl::StatusOr<MaddpgDiagnostics> d = learner->Update(rng);
  ASSERT_TRUE(d.ok());
  EXPECT_FALSE(d->updated);
  EXPECT_EQ(learner->actor().params(), actor);
  EXPECT_EQ(learner->num_updates(), 0);
  ASSERT_TRUE(learner->Store(RandomTransition(rng)).ok());
  d = learner->Update(rng);
  ASSERT_TRUE(d.ok());
  EXPECT_TRUE(d->updated);
  EXPECT_NE(learner->actor().params(), actor);
  EXPECT_EQ(learner->num_updates(), 1);
}

// One Update, replayed by hand from the documented pieces: the same batch and Gumbel draws, the FedAvg
// (mean) of the agents' actor gradients, fresh Adam steps, then Polyak targets.
TEST(FedMaddpgTest, UpdateIsCriticStepFedAvgActorStepAndPolyakTargets) {
  Rng rng(10);
  FedMaddpgOptions o = SmallOptions();
  o.tau_polyak = 0.25;
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, rng);
  ASSERT_TRUE(learner.ok());
  for (int k = 0; k < 12; ++k) ASSERT_TRUE(learner->Store(RandomTransition(rng)).ok());
  const FedMaddpg before = *learner;

  Rng update_rng(11);
  Rng replay_rng = update_rng;
  absl::StatusOr<MaddpgDiagnostics> d = learner->Update(update_rng);
  ASSERT_TRUE(d.ok() && d->updated);

  const MaddpgBatch batch = before.replay().Sample(o.batch_size, replay_rng);
  const Vector y = CriticTargets(before.target_actor(), before.target_critic(), batch, o.gamma);
  const LossAndGradient critic = CriticLoss(before.critic(), batch, y);
  Vector g_mean = Vector::Zero(before.actor().num_params());
  Scalar actor_loss = 0.0;
  for (int i = 0; i < kAgents; ++i) {
    const Matrix g = SampleGumbel(kActions, o.batch_size, replay_rng);
    const LossAndGradient local =
        ActorLoss(before.actor(), before.critic(), batch, i, g, o.temperature, o.logit_l2);
    g_mean += local.gradient / kAgents;
    actor_loss += local.loss / kAgents;
  }
  nn::Adam critic_adam(before.critic().num_params(), {.lr = o.critic_lr});
  nn::Adam actor_adam(before.actor().num_params(), {.lr = o.actor_lr});
  const Vector critic_new = before.critic().params() + critic_adam.Step(critic.gradient);
  const Vector actor_new = before.actor().params() + actor_adam.Step(g_mean);
  // The critic step is the same float computation as Update's, so it holds to 1e-12 in both
  // builds. The actor step is not: Update averages the agents' gradients with align::FedAvg
  // (adding float(1/3) g_i), g_mean above adds g_i / 3, so the two means differ by an ulp and a
  // parameter can round to the neighbouring float after the step. float32: 2 ulps of each
  // parameter, 2 * 2^-23 |theta| = 2.4e-7 |theta| (~1e-6) norm-wise; Adam's first step is
  // lr sign(g), so a step with another sign pattern (one agent's gradient instead of the mean)
  // moves parameters by 2 lr = 2e-4.
  EXPECT_LT((learner->critic().params() - critic_new).norm(), 1e-12);
  EXPECT_LT((learner->actor().params() - actor_new).norm(), Tol(1e-12, 2.4e-7 * actor_new.norm()));
  const Vector target_actor = 0.75 * before.target_actor().params() + 0.25 * actor_new;
  const Vector target_critic = 0.75 * before.target_critic().params() + 0.25 * critic_new;
  EXPECT_LT((learner->target_actor().params() - target_actor).norm(),
            Tol(1e-12, 2.4e-7 * target_actor.norm()));
  EXPECT_LT((learner->target_critic().params() - target_critic).norm(), 1e-12);
  EXPECT_NEAR(d->critic_loss, critic.loss, 1e-12);
  EXPECT_NEAR(d->actor_loss, actor_loss, 1e-12);
  EXPECT_NEAR(d->q_mean, critic.q_mean, 1e-12);
  EXPECT_NEAR(d->target_mean, y.mean(), 1e-12);
  EXPECT_EQ(update_rng.Next(), replay_rng.Next()) << "Update drew a different number of values";
}

// The old Update, spelled out from the documented pieces exactly as it evaluated them (one agent at
// a time, align::FedAvg, in-place Adam steps, Polyak): the definition the batched evaluation must
// reproduce bit for bit.
struct ReferenceStep {
  Vector actor, critic, target_actor, target_critic;
  MaddpgDiagnostics d;
};
ReferenceStep PerAgentUpdate(const FedMaddpg& before, Rng& rng) {
  const FedMaddpgOptions& o = before.options();
  const MaddpgBatch batch = before.replay().Sample(o.batch_size, rng);
  const Vector y = CriticTargets(before.target_actor(), before.target_critic(), batch, o.gamma);
  const LossAndGradient critic = CriticLoss(before.critic(), batch, y);
  std::vector<align::ClientUpdate> uploads(o.num_agents);
  Scalar actor_loss = 0.0;
  for (int i = 0; i < o.num_agents; ++i) {
    const Matrix g = SampleGumbel(o.num_actions, batch.size(), rng);
    LossAndGradient local =
        ActorLoss(before.actor(), before.critic(), batch, i, g, o.temperature, o.logit_l2);
    actor_loss += local.loss / o.num_agents;
    uploads[i] = align::ClientUpdate{.client_id = i, .g = std::move(local.gradient)};
  }
  const absl::StatusOr<align::Aggregate> actor_grad = align::FedAvg(uploads);
  EXPECT_TRUE(actor_grad.ok());
  ReferenceStep r{.actor = before.actor().params(),
                  .critic = before.critic().params(),
                  .target_actor = before.target_actor().params(),
                  .target_critic = before.target_critic().params(),
                  .d = {}};
  nn::Adam critic_adam = before.critic_adam(), actor_adam = before.actor_adam();
  critic_adam.StepInPlace(critic.gradient, r.critic);
  actor_adam.StepInPlace(actor_grad->g_agg, r.actor);
  const Scalar tau = static_cast<Scalar>(o.tau_polyak);
  r.target_actor = ((1.0 - tau) * r.target_actor + tau * r.actor).eval();
  r.target_critic = ((1.0 - tau) * r.target_critic + tau * r.critic).eval();
  r.d = {.updated = true,
         .critic_loss = critic.loss,
         .actor_loss = actor_loss,
         .q_mean = critic.q_mean,
         .target_mean = y.mean(),
         .critic_grad_norm = critic.gradient.norm(),
         .actor_grad_norm = actor_grad->g_agg.norm()};
  return r;
}

// Update's batched evaluation (one pass per network over every agent's columns) against the
// per-agent definition, bit for bit, over consecutive iterations: a wrong block, a wrong column of
// the critic's input gradient or a critic parameter gradient taken over the relaxed columns changes
// the bits. Both shapes take the batched path (asserted), one of them the paper's critic and actor
// widths with N = 4.
TEST(FedMaddpgTest, BatchedUpdateIsBitIdenticalToThePerAgentDefinition) {
  struct Shape {
    int agents, obs, state, actions, batch;
    std::vector<int> hidden;
  };
  for (const Shape& shape : {Shape{3, 5, 6, 4, 16, {16, 8}}, Shape{4, 35, 88, 7, 64, {128, 128}}}) {
    SCOPED_TRACE(shape.batch);
    FedMaddpgOptions o;
    o.num_agents = shape.agents;
    o.obs_dim = shape.obs;
    o.state_dim = shape.state;
    o.num_actions = shape.actions;
    o.actor_hidden = o.critic_hidden = shape.hidden;
    o.batch_size = shape.batch;
    o.replay_capacity = 4 * shape.batch;
    o.warmup = shape.batch;
    o.tau_polyak = 0.25;
    o.logit_l2 = 0.05;
    Rng rng(21);
    absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, rng);
    ASSERT_TRUE(learner.ok());
    ASSERT_TRUE(learner->batched_update());
    for (int k = 0; k < 3 * shape.batch; ++k) {
      MaddpgTransition t;
      t.state = RandomMatrix(o.state_dim, 1, rng);
      t.next_state = RandomMatrix(o.state_dim, 1, rng);
      t.obs = RandomMatrix(o.obs_dim, o.num_agents, rng);
      t.next_obs = RandomMatrix(o.obs_dim, o.num_agents, rng);
      for (int i = 0; i < o.num_agents; ++i) {
        t.actions.push_back(static_cast<int>(rng.UniformInt(o.num_actions)));
      }
      t.reward = rng.Normal();
      t.done = rng.Uniform() < 0.2;
      ASSERT_TRUE(learner->Store(t).ok());
    }
    for (int step = 0; step < 4; ++step) {
      const FedMaddpg before = *learner;
      Rng update_rng(100 + step);
      Rng reference_rng = update_rng;
      const absl::StatusOr<MaddpgDiagnostics> d = learner->Update(update_rng);
      ASSERT_TRUE(d.ok() && d->updated);
      const ReferenceStep r = PerAgentUpdate(before, reference_rng);
      EXPECT_EQ(learner->critic().params(), r.critic) << "step " << step;
      EXPECT_EQ(learner->actor().params(), r.actor) << "step " << step;
      EXPECT_EQ(learner->target_critic().params(), r.target_critic) << "step " << step;
      EXPECT_EQ(learner->target_actor().params(), r.target_actor) << "step " << step;
      EXPECT_EQ(d->critic_loss, r.d.critic_loss);
      EXPECT_EQ(d->actor_loss, r.d.actor_loss);
      EXPECT_EQ(d->q_mean, r.d.q_mean);
      EXPECT_EQ(d->target_mean, r.d.target_mean);
      EXPECT_EQ(d->critic_grad_norm, r.d.critic_grad_norm);
      EXPECT_EQ(d->actor_grad_norm, r.d.actor_grad_norm);
      EXPECT_EQ(update_rng.Next(), reference_rng.Next()) << "a different number of draws";
    }
  }
  // A batch the GEMM panels do not divide takes the per-agent evaluation.
  Rng rng(0);
  EXPECT_FALSE(FedMaddpg::Create(SmallOptions(), rng)->batched_update());
}

TEST(FedMaddpgTest, SaveRestoreRoundTripsBitExactly) {
  Rng rng(12);
  FedMaddpgOptions o = SmallOptions();
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, rng);
  ASSERT_TRUE(learner.ok());
  for (int k = 0; k < 20; ++k) {  // wraps the 16-slot ring
    ASSERT_TRUE(learner->Store(RandomTransition(rng)).ok());
    ASSERT_TRUE(learner->Update(rng).ok());
  }
  ASSERT_GT(learner->num_updates(), 0);
  const std::string saved = learner->Save();

  Rng other_rng(99);
  absl::StatusOr<FedMaddpg> copy = FedMaddpg::Create(o, other_rng);
  ASSERT_TRUE(copy.ok());
  ASSERT_NE(copy->actor().params(), learner->actor().params());
  ASSERT_TRUE(copy->Restore(saved).ok());
  EXPECT_EQ(copy->Save(), saved);
  EXPECT_EQ(copy->actor().params(), learner->actor().params());
  EXPECT_EQ(copy->critic().params(), learner->critic().params());
  EXPECT_EQ(copy->target_actor().params(), learner->target_actor().params());
  EXPECT_EQ(copy->target_critic().params(), learner->target_critic().params());
  EXPECT_EQ(copy->actor_adam().m(), learner->actor_adam().m());
  EXPECT_EQ(copy->actor_adam().v(), learner->actor_adam().v());
  EXPECT_EQ(copy->actor_adam().t(), learner->actor_adam().t());
  EXPECT_EQ(copy->critic_adam().m(), learner->critic_adam().m());
  EXPECT_EQ(copy->critic_adam().t(), learner->critic_adam().t());
  EXPECT_EQ(copy->num_updates(), learner->num_updates());
  ASSERT_EQ(copy->replay().size(), learner->replay().size());
  std::vector<int> all(learner->replay().size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  const MaddpgBatch x = learner->replay().Gather(all), y = copy->replay().Gather(all);
  EXPECT_EQ(x.state, y.state);
  EXPECT_EQ(x.next_obs[2], y.next_obs[2]);
  EXPECT_EQ(x.actions, y.actions);
  EXPECT_EQ(x.reward, y.reward);
  EXPECT_EQ(x.done, y.done);

  // The restored learner continues exactly as the original.
  Rng r1(13), r2(13);
  const MaddpgTransition t = RandomTransition(rng);
  ASSERT_TRUE(learner->Store(t).ok());
  ASSERT_TRUE(copy->Store(t).ok());
  ASSERT_TRUE(learner->Update(r1).ok());
  ASSERT_TRUE(copy->Update(r2).ok());
  EXPECT_EQ(copy->Save(), learner->Save());
}

TEST(FedMaddpgTest, RestoreRejectsBadCheckpointsAndChangesNothing) {
  Rng rng(14);
  FedMaddpgOptions o = SmallOptions();
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, rng);
  ASSERT_TRUE(learner.ok());
  for (int k = 0; k < 12; ++k) ASSERT_TRUE(learner->Store(RandomTransition(rng)).ok());
  const std::string saved = learner->Save();

  absl::StatusOr<FedMaddpg> target = FedMaddpg::Create(o, rng);
  ASSERT_TRUE(target.ok());
  const std::string untouched = target->Save();
  EXPECT_FALSE(target->Restore(saved.substr(0, saved.size() - 3)).ok());
  EXPECT_FALSE(target->Restore(saved + "x").ok());
  EXPECT_FALSE(target->Restore("").ok());
  std::string bad_tag = saved;
  bad_tag[12] = 'X';  // inside the "scfl.FedMaddpg.v1" tag
  EXPECT_FALSE(target->Restore(bad_tag).ok());
  EXPECT_EQ(target->Save(), untouched);

  FedMaddpgOptions wider = o;
  wider.obs_dim = kObs + 1;
  absl::StatusOr<FedMaddpg> mismatched = FedMaddpg::Create(wider, rng);
  ASSERT_TRUE(mismatched.ok());
  EXPECT_EQ(mismatched->Restore(saved).code(), absl::StatusCode::kInvalidArgument);
}

// Two agents x 3 actions, one state, one step per episode. The payoff's unique optimum is the joint
// action (2, 1), away from (0, 0); the shared actor tells the agents apart by a one-hot id.
TEST(FedMaddpgTest, LearnsACooperativeMatrixGame) {
  constexpr Scalar kPayoff[3][3] = {{0.1, 0.0, 0.2}, {0.0, 0.3, 0.0}, {0.2, 1.0, 0.3}};
  FedMaddpgOptions o;
  o.num_agents = 2;
  o.obs_dim = 2;
  o.state_dim = 1;
  o.num_actions = 3;
  o.actor_hidden = {64, 64};
  o.critic_hidden = {64, 64};
  o.batch_size = 64;
  o.replay_capacity = 4000;
  o.warmup = 256;
  Rng init = Rng::Stream(2024, "init");
  absl::StatusOr<FedMaddpg> learner = FedMaddpg::Create(o, init);
  ASSERT_TRUE(learner.ok());
  Rng act_rng = Rng::Stream(2024, "act"), update_rng = Rng::Stream(2024, "update");
  const Matrix obs = Matrix::Identity(2, 2);
  MaddpgTransition t;
  t.state = Vector::Ones(1);
  t.next_state = Vector::Ones(1);
  t.obs = obs;
  t.next_obs = obs;
  t.done = true;
  constexpr int kSteps = 1000;  // every seed of 1..10 is greedy-optimal by step 500
  for (int step = 0; step < kSteps; ++step) {
    t.actions = learner->ActAll(obs, /*explore=*/true, act_rng);
    t.reward = kPayoff[t.actions[0]][t.actions[1]];
    ASSERT_TRUE(learner->Store(t).ok());
    ASSERT_TRUE(learner->Update(update_rng).ok());
  }
  Rng unused(0);
  EXPECT_EQ(learner->ActAll(obs, /*explore=*/false, unused), (std::vector<int>{2, 1}));
  // The critic ranks the optimum first.
  Matrix x = Matrix::Zero(7, 9);
  for (int a0 = 0; a0 < 3; ++a0) {
    for (int a1 = 0; a1 < 3; ++a1) {
      x(0, 3 * a0 + a1) = 1.0;
      x(1 + a0, 3 * a0 + a1) = 1.0;
      x(4 + a1, 3 * a0 + a1) = 1.0;
    }
  }
  const Matrix q = learner->critic().Forward(x);
  Eigen::Index best;
  q.row(0).maxCoeff(&best);
  EXPECT_EQ(best, 3 * 2 + 1);
  EXPECT_NEAR(q(0, 7), 1.0, 0.1);
}

}  // namespace
}  // namespace scfl::baselines
