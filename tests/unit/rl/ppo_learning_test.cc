// End-to-end learning checks: PPO (ppo.h) + Adam + Mlp + the categorical head + RolloutBuffer + GAE
// solve small contextual bandits with a fixed seed and a fixed budget.
#include <vector>

#include <gtest/gtest.h>

#include "core/nn/adam.h"
#include "core/nn/categorical.h"
#include "core/nn/mlp.h"
#include "core/rl/gae.h"
#include "core/rl/ppo.h"
#include "core/rl/rollout_buffer.h"

namespace scfl::rl {
namespace {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

constexpr int kContexts = 4, kArms = 4;

// rewards[k](c, a): mean reward of objective k for arm a in context c.
struct Bandit {
  std::vector<Matrix> rewards;
  Scalar noise = 0.1;  // Gaussian reward noise
};

// Trains a fresh actor with PPO for `iterations` rounds of 256 single-step episodes (4 epochs of
// 4 minibatches of 64 each) and returns pi(a | c) as a contexts x arms matrix.
Matrix TrainAndGetPolicy(const Bandit& bandit, const Vector& weights, int iterations, uint64_t seed) {
  const int k_count = static_cast<int>(bandit.rewards.size());
  Rng init = Rng::Stream(seed, "actor-init");
  nn::Mlp actor({.input = kContexts, .hidden = {32}, .output = kArms, .output_gain = 0.01}, init);
  nn::Adam adam(actor.num_params(), {.lr = 3e-3});
  Rng env = Rng::Stream(seed, "env");
  Rng act = Rng::Stream(seed, "act");
  Rng shuffle = Rng::Stream(seed, "minibatches");
  RolloutBuffer buffer(kContexts, k_count);
  const PpoOptions options{.clip_epsilon = 0.2, .entropy_coef = 0.01};
  const int episodes = 256;
  for (int it = 0; it < iterations; ++it) {
    buffer.Clear();
    Matrix obs = Matrix::Zero(kContexts, episodes);
    std::vector<int> contexts(episodes);
    for (int e = 0; e < episodes; ++e) {
      contexts[e] = static_cast<int>(env.UniformInt(kContexts));
      obs(contexts[e], e) = 1.0;
    }
    const Matrix logits = actor.Forward(obs);
    const Matrix log_pi = nn::LogSoftmax(logits);
    for (int e = 0; e < episodes; ++e) {
      const int a = nn::Sample(logits.col(e), act);
      Vector r(k_count);
      for (int k = 0; k < k_count; ++k) {
        r(k) = bandit.rewards[k](contexts[e], a) + bandit.noise * env.Normal();
      }
      EXPECT_TRUE(buffer.Add(obs.col(e), a, log_pi(a, e), r, /*done=*/true).ok());
    }
    // Single-step episodes with no critic: V = 0, so the GAE advantage is the reward vector.
    absl::StatusOr<GaeResult> gae = VectorGae(buffer.Rewards(), Matrix::Zero(episodes + 1, k_count),
                                              buffer.dones());
    EXPECT_TRUE(gae.ok());
    for (int epoch = 0; epoch < 4; ++epoch) {
      for (const std::vector<int>& idx : MinibatchIndices(episodes, 64, shuffle)) {
        absl::StatusOr<PpoMinibatch> mb = buffer.Minibatch(idx, gae->advantages);
        EXPECT_TRUE(mb.ok());
        absl::StatusOr<PpoGradients> g = ObjectiveWiseGradients(actor, *mb, weights, options);
        EXPECT_TRUE(g.ok());
        const Vector grad = g->objective_grads.rowwise().sum() + g->entropy_grad;
        actor.set_params(actor.params() + adam.Step(grad));
      }
    }
  }
  const Matrix probs =
      nn::LogSoftmax(actor.Forward(Matrix::Identity(kContexts, kContexts))).array().exp();
  return probs.transpose();
}

TEST(PpoLearningTest, SolvesContextualBandit) {
  // Optimal arms 2, 1, 3, 2 (never arm 0); the runner-up is 0.4 below the optimum.
  Matrix r(kContexts, kArms);
  r << 0.2, 0.5, 1.0, 0.6,
       0.6, 1.0, 0.0, 0.3,
       0.1, 0.4, 0.6, 1.0,
       0.6, 0.0, 1.0, 0.2;
  const Bandit bandit{.rewards = {r}};
  const Matrix pi = TrainAndGetPolicy(bandit, Vector::Ones(1), /*iterations=*/30, /*seed=*/1);
  const int optimum[kContexts] = {2, 1, 3, 2};
  for (int c = 0; c < kContexts; ++c) {
    EXPECT_GE(pi(c, optimum[c]), 0.9) << "context " << c << ": pi = " << pi.row(c);
  }
}

TEST(PpoLearningTest, SolvesTwoObjectiveBanditAtTheWeightedOptimum) {
  // Per context, arm x is best for objective 1, arm y for objective 2, and arm z is second-best for
  // both but the unique optimum of 0.5 r1 + 0.5 r2 (0.8 vs 0.5): only the combination finds it.
  const int x[kContexts] = {0, 3, 1, 2}, y[kContexts] = {1, 0, 2, 3}, z[kContexts] = {3, 2, 0, 1};
  Matrix r1 = Matrix::Constant(kContexts, kArms, 0.1), r2 = r1;
  for (int c = 0; c < kContexts; ++c) {
    r1(c, x[c]) = 1.0;
    r2(c, x[c]) = 0.0;
    r1(c, y[c]) = 0.0;
    r2(c, y[c]) = 1.0;
    r1(c, z[c]) = 0.8;
    r2(c, z[c]) = 0.8;
  }
  const Bandit bandit{.rewards = {r1, r2}};
  Vector w(2);
  w << 0.5, 0.5;
  const Matrix pi = TrainAndGetPolicy(bandit, w, /*iterations=*/30, /*seed=*/2);
  for (int c = 0; c < kContexts; ++c) {
    EXPECT_GE(pi(c, z[c]), 0.9) << "context " << c << ": pi = " << pi.row(c);
  }
}

}  // namespace
}  // namespace scfl::rl
