#include "core/rl/ppo.h"

#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "core/nn/categorical.h"
#include "tests/unit/nn/gradient_check.h"
#include "tests/unit/tolerance.h"

namespace scfl::rl {
namespace {

using nn::Activation;
using nn::Matrix;
using nn::Mlp;
using nn::Scalar;
using nn::Vector;
using nn::testing::FiniteDifference;
using nn::testing::RelativeError;
using scfl::testing::kFdStep;
using scfl::testing::Tol;

constexpr int kObs = 6, kActions = 5, kBatch = 24, kK = 3;
constexpr Scalar kEps = 0.2;

Mlp MakeActor(Activation activation, Rng& rng) {
  Mlp actor({.input = kObs, .hidden = {16, 12}, .output = kActions, .activation = activation,
             .output_gain = 1.0},
            rng);
  Vector p = actor.params();
  for (Eigen::Index i = 0; i < p.size(); ++i) p(i) += 0.05 * rng.Normal();
  actor.set_params(p);
  return actor;
}

// A minibatch whose ratios are spread over [0.6, 1.6] but at least 0.02 away from the clip edges
// 1 +- eps (so a finite-difference step never crosses a kink), with advantages of both signs and
// different scales per objective.
PpoMinibatch MakeMinibatch(const Mlp& actor, Rng& rng, int batch = kBatch) {
  const int kBatch = batch;
  PpoMinibatch mb;
  mb.obs.resize(kObs, kBatch);
  for (Eigen::Index i = 0; i < mb.obs.size(); ++i) mb.obs(i) = rng.Normal();
  for (int b = 0; b < kBatch; ++b) mb.actions.push_back(static_cast<int>(rng.UniformInt(kActions)));
  const Vector logp = nn::LogProb(actor.Forward(mb.obs), mb.actions);
  mb.old_log_probs.resize(kBatch);
  for (int b = 0; b < kBatch; ++b) {
    Scalar ratio;
    do {
      ratio = rng.Uniform(0.6, 1.6);
    } while (std::abs(ratio - (1 - kEps)) < 0.02 || std::abs(ratio - (1 + kEps)) < 0.02);
    mb.old_log_probs(b) = logp(b) - std::log(ratio);
  }
  mb.advantages.resize(kBatch, kK);
  for (int k = 0; k < kK; ++k)
    for (int b = 0; b < kBatch; ++b) mb.advantages(b, k) = (k + 1.0) * rng.Normal() + 0.3 * k;
  return mb;
}

// The advantages as the objective uses them, computed independently of ppo.cc.
Matrix UsedAdvantages(const Matrix& a, bool normalize) {
  if (!normalize) return a;
  Matrix out = a;
  for (Eigen::Index k = 0; k < a.cols(); ++k) {
    const Scalar mean = a.col(k).mean();
    Scalar var = 0;
    for (Eigen::Index b = 0; b < a.rows(); ++b) var += (a(b, k) - mean) * (a(b, k) - mean);
    var /= static_cast<Scalar>(a.rows() - 1);
    out.col(k) = (a.col(k).array() - mean) / (std::sqrt(var) + 1e-8);
  }
  return out;
}

// Reference L_k(theta) = -w_k mean_b min(ratio A, clip(ratio) A).
Scalar ReferenceLoss(const Mlp& actor, const PpoMinibatch& mb, const Matrix& adv, Scalar w, int k) {
  const Vector logp = nn::LogProb(actor.Forward(mb.obs), mb.actions);
  Scalar sum = 0;
  for (int b = 0; b < kBatch; ++b) {
    const Scalar ratio = std::exp(logp(b) - mb.old_log_probs(b));
    sum += std::min(ratio * adv(b, k), std::clamp(ratio, 1 - kEps, 1 + kEps) * adv(b, k));
  }
  return -w * sum / kBatch;
}

class PpoGradientTest : public ::testing::TestWithParam<std::tuple<Activation, bool>> {};

TEST_P(PpoGradientTest, EveryObjectiveColumnMatchesFiniteDifferencesOfItsLoss) {
  const auto [activation, normalize] = GetParam();
  Rng rng(17);
  Mlp actor = MakeActor(activation, rng);
  const PpoMinibatch mb = MakeMinibatch(actor, rng);
  Vector w(kK);
  w << 0.5, 1.5, 0.8;
  PpoOptions options{.clip_epsilon = kEps, .entropy_coef = 0.03, .normalize_advantages = normalize};
  absl::StatusOr<PpoGradients> g = ObjectiveWiseGradients(actor, mb, w, options);
  ASSERT_TRUE(g.ok()) << g.status();
  ASSERT_EQ(g->objective_grads.rows(), actor.num_params());
  ASSERT_EQ(g->objective_grads.cols(), kK);

  const Matrix adv = UsedAdvantages(mb.advantages, normalize);
  const Vector logp = nn::LogProb(actor.Forward(mb.obs), mb.actions);
  Mlp probe = actor;
  for (int k = 0; k < kK; ++k) {
    // The test is only meaningful if objective k has both clipped and unclipped samples.
    int clipped = 0;
    for (int b = 0; b < kBatch; ++b) {
      const Scalar ratio = std::exp(logp(b) - mb.old_log_probs(b));
      if (std::clamp(ratio, 1 - kEps, 1 + kEps) * adv(b, k) < ratio * adv(b, k)) ++clipped;
    }
    ASSERT_GT(clipped, 0) << "objective " << k;
    ASSERT_LT(clipped, kBatch) << "objective " << k;

    auto loss = [&](const Vector& theta) {
      probe.set_params(theta);
      return ReferenceLoss(probe, mb, adv, w(k), k);
    };
    // F = w_k mean_b |ratio_b A_bk|, the size of the terms the loss sums (it may cancel to less).
    Scalar term_scale = 0;
    for (int b = 0; b < kBatch; ++b) {
      term_scale += std::abs(std::exp(logp(b) - mb.old_log_probs(b)) * adv(b, k));
    }
    term_scale *= w(k) / kBatch;
    // float32: 3e-3. The loss carries rounding noise df ~ eps F per evaluation (eps = 6e-8;
    // F <= 2 |g| for these objectives), so a central difference is off by ~df / h and the P = 381
    // components together by sqrt(P) eps F / (h |g|) <= 20 * 6e-8 * 2 / 3e-3 = 8e-4 relative;
    // with ReLU a step of 3e-3 also crosses a few pre-activation kinks, which costs 1.4e-3 at this
    // h (the same in the double build, so not rounding). A lost weight w_k or a sign is off by
    // O(1), keeping the clipped samples in the gradient by > 0.3.
    const Vector fd = FiniteDifference(loss, actor.params(), kFdStep);
    EXPECT_LT(RelativeError(g->objective_grads.col(k), fd), Tol(1e-6, 3e-3)) << "objective " << k;
    // float32: 16 eps F: each term is a few roundings of exp, min and clip off, the mean of
    // B = 24 adds ~sqrt(B) eps.
    EXPECT_NEAR(g->diagnostics.loss(k), ReferenceLoss(actor, mb, adv, w(k), k),
                Tol(1e-13, 16 * 6e-8 * term_scale));
    EXPECT_NEAR(g->diagnostics.surrogate(k), -g->diagnostics.loss(k) / w(k), 1e-13);
  }

  auto entropy_loss = [&](const Vector& theta) {
    probe.set_params(theta);
    return -options.entropy_coef * nn::Entropy(probe.Forward(mb.obs)).mean();
  };
  // float32: 6e-3. The entropy of a near-uniform policy is large next to its gradient
  // (|L_H| = 0.045, |g| = 0.006 with tanh, 0.013 with ReLU), so the rounding noise eps |L_H| / h
  // over sqrt(P) components gives sqrt(P) eps |L_H| / (h |g|) = 3e-3 with tanh, and 1.4e-3 plus
  // the 2.6e-3 of the ReLU kinks (as in double at this h) with ReLU. A lost c_ent or a sign is off
  // by O(1).
  EXPECT_LT(RelativeError(g->entropy_grad, FiniteDifference(entropy_loss, actor.params(), kFdStep)),
            Tol(1e-6, 6e-3));
}

INSTANTIATE_TEST_SUITE_P(ActivationsAndNormalisation, PpoGradientTest,
                         ::testing::Combine(::testing::Values(Activation::kTanh, Activation::kRelu),
                                            ::testing::Bool()));

TEST(PpoTest, DiagnosticsMatchDefinitions) {
  Rng rng(3);
  Mlp actor = MakeActor(Activation::kTanh, rng);
  const PpoMinibatch mb = MakeMinibatch(actor, rng);
  const Vector w = Vector::Ones(kK);
  absl::StatusOr<PpoGradients> g = ObjectiveWiseGradients(actor, mb, w, {.clip_epsilon = kEps});
  ASSERT_TRUE(g.ok());
  const Matrix logits = actor.Forward(mb.obs);
  const Vector log_ratio = nn::LogProb(logits, mb.actions) - mb.old_log_probs;
  Scalar kl = 0, clipped = 0;
  for (int b = 0; b < kBatch; ++b) {
    const Scalar ratio = std::exp(log_ratio(b));
    kl += (ratio - 1) - log_ratio(b);
    clipped += std::abs(ratio - 1) > kEps ? 1 : 0;
  }
  // Each term (ratio - 1) - log ratio cancels values of size ~1: float32 rounds it at ~eps = 6e-8
  // (its order of operations depends on the instruction set), double at ~1e-16.
  EXPECT_NEAR(g->diagnostics.approx_kl, kl / kBatch, Tol(1e-14, 1e-6));
  EXPECT_GT(g->diagnostics.approx_kl, 0);
  EXPECT_DOUBLE_EQ(g->diagnostics.clip_fraction, clipped / kBatch);
  EXPECT_GT(g->diagnostics.clip_fraction, 0);
  EXPECT_LT(g->diagnostics.clip_fraction, 1);
  EXPECT_NEAR(g->diagnostics.entropy, nn::Entropy(logits).mean(), Tol(1e-14, 1e-6));
}

// At ratio 1 (old = current policy) and without normalisation, column k must be the vanilla policy
// gradient -w_k mean_b A_bk grad log pi(a_b | o_b), computed here through Mlp::Backward.
TEST(PpoTest, AtRatioOneEqualsVanillaPolicyGradient) {
  Rng rng(5);
  Mlp actor = MakeActor(Activation::kTanh, rng);
  PpoMinibatch mb = MakeMinibatch(actor, rng);
  nn::MlpCache cache;
  const Matrix logits = actor.Forward(mb.obs, &cache);
  mb.old_log_probs = nn::LogProb(logits, mb.actions);
  Vector w(kK);
  w << 1.0, 0.25, 2.0;
  absl::StatusOr<PpoGradients> g = ObjectiveWiseGradients(
      actor, mb, w, {.clip_epsilon = kEps, .entropy_coef = 0, .normalize_advantages = false});
  ASSERT_TRUE(g.ok());
  const Matrix dlogp = nn::DLogProbDLogits(logits, mb.actions);
  for (int k = 0; k < kK; ++k) {
    Vector expected = Vector::Zero(actor.num_params());
    const Vector scale = (-w(k) / kBatch) * mb.advantages.col(k);
    actor.Backward(cache, dlogp * scale.asDiagonal(), &expected);
    // float32: 1e-6 (16 eps): two float backward passes summing the same B = 24 per-sample terms
    // in different orders (a weighted GEMM against a diagonal-scaled upstream), a few roundings per
    // layer each; a lost w_k, 1 / B or sign is off by O(1).
    EXPECT_LT(RelativeError(g->objective_grads.col(k), expected), Tol(1e-12, 1e-6))
        << "objective " << k;
  }
  EXPECT_EQ(g->entropy_grad.squaredNorm(), 0.0);
  EXPECT_NEAR(g->diagnostics.approx_kl, 0.0, 1e-15);
}

TEST(PpoTest, NormalisationMakesGradientsInvariantToAdvantageShiftAndScale) {
  Rng rng(8);
  Mlp actor = MakeActor(Activation::kRelu, rng);
  PpoMinibatch mb = MakeMinibatch(actor, rng);
  const Vector w = Vector::Ones(kK);
  // advantage_eps = 0 makes the invariance exact (eps / std differs between the two scales).
  const PpoOptions options{.advantage_eps = 0.0};
  absl::StatusOr<PpoGradients> g1 = ObjectiveWiseGradients(actor, mb, w, options);
  mb.advantages.col(1) = 7.0 * mb.advantages.col(1).array() + 3.0;
  absl::StatusOr<PpoGradients> g2 = ObjectiveWiseGradients(actor, mb, w, options);
  ASSERT_TRUE(g1.ok() && g2.ok());
  // float32: 1e-6 (16 eps). The normalised advantages of 7 A + 3 differ from those of A by the
  // rounding of the shifted values, mean and std (a few eps relative to (|A| + |mean|) / std, here
  // O(1)); without normalisation the gradient would be 7x, off by 6.
  EXPECT_LT(RelativeError(g1->objective_grads.col(1), g2->objective_grads.col(1)),
            Tol(1e-13, 1e-6));
  EXPECT_EQ(g1->objective_grads.col(0), g2->objective_grads.col(0));
}

TEST(PpoTest, WorkspaceReuseGivesIdenticalResults) {
  Rng rng(9);
  Mlp actor = MakeActor(Activation::kTanh, rng);
  const PpoMinibatch mb = MakeMinibatch(actor, rng);
  const Vector w = Vector::Ones(kK);
  PpoWorkspace ws;
  PpoGradients out;
  ASSERT_TRUE(ObjectiveWiseGradients(actor, mb, w, {}, &ws, &out).ok());
  const Matrix first = out.objective_grads;
  ASSERT_TRUE(ObjectiveWiseGradients(actor, mb, w, {}, &ws, &out).ok());
  EXPECT_EQ(first, out.objective_grads);  // results overwrite, not accumulate
}

// ObjectiveGram + CombinedGradient against the explicit K gradients of ObjectiveWiseGradients:
// the Gram matrix of the columns, and sum_k c_k g_k + the entropy gradient, to rounding. B = 24
// takes the per-sample Gram path, B = 60 the direct one (B * 67 > 2 K P = 2286).
TEST(PpoTest, GramAndCombinedGradientMatchTheExplicitObjectiveGradients) {
  for (int batch : {1, 24, 60}) {
    for (Scalar entropy_coef : {0.0, 0.05}) {
      Rng rng(11 + batch);
      const Mlp actor = MakeActor(Activation::kTanh, rng);
      const PpoMinibatch mb = MakeMinibatch(actor, rng, batch);
      const Vector w = (Vector(kK) << 0.2, 0.3, 0.8).finished();
      PpoOptions options;
      options.entropy_coef = entropy_coef;
      absl::StatusOr<PpoGradients> explicit_grads = ObjectiveWiseGradients(actor, mb, w, options);
      ASSERT_TRUE(explicit_grads.ok()) << explicit_grads.status();
      const Matrix& g = explicit_grads->objective_grads;
      const Matrix reference_gram = g.transpose() * g;

      PpoWorkspace ws;
      Matrix gram;
      PpoDiagnostics diag;
      ASSERT_TRUE(ObjectiveGram(actor, mb, w, options, &ws, &gram, &diag).ok());
      ASSERT_EQ(gram.rows(), kK);
      ASSERT_EQ(gram.cols(), kK);
      const Scalar scale = reference_gram.diagonal().maxCoeff();
      // float32: 2e-6 scale: an inner product of two P = 381 float vectors rounds to ~sqrt(P) eps
      // = 1.2e-6 of |g_k| |g_j| <= scale; the per-sample path sums B^2 Gram terms instead.
      // Dropping a layer's bias term (the + 1 of x_b . x_c + 1) is off by several percent.
      EXPECT_LE((gram - reference_gram).cwiseAbs().maxCoeff(), Tol(1e-12, 2e-6) * scale)
          << "B = " << batch;
      EXPECT_EQ(diag.entropy, explicit_grads->diagnostics.entropy);
      EXPECT_EQ(diag.surrogate, explicit_grads->diagnostics.surrogate);

      const Vector c = (Vector(kK) << 1.0, -0.4, 2.5).finished();
      Vector combined;
      CombinedGradient(actor, c, &ws, &combined);
      const Vector expected = g * c + explicit_grads->entropy_grad;
      // float32: 1e-6 (16 eps): one backward pass with the combined per-sample weights against the
      // sum of K explicit columns, the B <= 60 sample terms summed in a different order.
      EXPECT_LE((combined - expected).norm(), Tol(1e-12, 1e-6) * expected.norm())
          << "B = " << batch << ", c_ent = " << entropy_coef;
      // Phase 2 reads the workspace without consuming it.
      Vector again;
      CombinedGradient(actor, c, &ws, &again);
      EXPECT_EQ(again, combined);
    }
  }
}

TEST(PpoTest, RejectsMalformedMinibatches) {
  Rng rng(10);
  Mlp actor = MakeActor(Activation::kTanh, rng);
  const PpoMinibatch good = MakeMinibatch(actor, rng);
  const Vector w = Vector::Ones(kK);
  auto code = [&](const PpoMinibatch& mb, const Vector& weights, PpoOptions o = {}) {
    return ObjectiveWiseGradients(actor, mb, weights, o).status().code();
  };
  ASSERT_EQ(code(good, w), absl::StatusCode::kOk);
  EXPECT_EQ(code(good, Vector::Ones(kK + 1)), absl::StatusCode::kInvalidArgument);
  PpoMinibatch bad = good;
  bad.actions[3] = kActions;
  EXPECT_EQ(code(bad, w), absl::StatusCode::kInvalidArgument);
  bad = good;
  bad.advantages(2, 1) = std::nan("");
  EXPECT_EQ(code(bad, w), absl::StatusCode::kInvalidArgument);
  bad = good;
  bad.old_log_probs.conservativeResize(kBatch - 1);
  EXPECT_EQ(code(bad, w), absl::StatusCode::kInvalidArgument);
  bad = good;
  bad.obs.conservativeResize(kObs + 1, kBatch);
  EXPECT_EQ(code(bad, w), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code(good, w, {.clip_epsilon = -0.1}), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::rl
