#include "core/rl/ppo.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"
#include "core/nn/categorical.h"

namespace scfl::rl {
namespace {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

absl::Status Validate(const nn::Mlp& actor, const PpoMinibatch& batch, const Vector& weights,
                      const PpoOptions& options) {
  const Eigen::Index b = batch.obs.cols();
  if (batch.obs.rows() != actor.spec().input) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PPO: obs has %d rows, actor input is %d", batch.obs.rows(), actor.spec().input));
  }
  if (b == 0) return absl::InvalidArgumentError("PPO: empty minibatch");
  if (static_cast<Eigen::Index>(batch.actions.size()) != b || batch.old_log_probs.size() != b ||
      batch.advantages.rows() != b) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PPO: batch of %d observations but %d actions, %d old_log_probs, %d advantage rows", b,
        batch.actions.size(), batch.old_log_probs.size(), batch.advantages.rows()));
  }
  if (batch.advantages.cols() == 0 || weights.size() != batch.advantages.cols()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PPO: %d objective weights for %d advantage columns (need K >= 1 of each)", weights.size(),
        batch.advantages.cols()));
  }
  for (int a : batch.actions) {
    if (a < 0 || a >= actor.spec().output) {
      return absl::InvalidArgumentError(
          absl::StrFormat("PPO: action %d outside [0, %d)", a, actor.spec().output));
    }
  }
  if (!batch.obs.allFinite()) return absl::InvalidArgumentError("PPO: obs has NaN/Inf");
  if (!batch.old_log_probs.allFinite()) {
    return absl::InvalidArgumentError("PPO: old_log_probs has NaN/Inf");
  }
  if (!batch.advantages.allFinite()) return absl::InvalidArgumentError("PPO: advantages has NaN/Inf");
  if (!weights.allFinite()) return absl::InvalidArgumentError("PPO: weights has NaN/Inf");
  if (!(options.clip_epsilon >= 0 && options.clip_epsilon < 1)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("PPO: clip_epsilon %g outside [0, 1)", options.clip_epsilon));
  }
  if (!std::isfinite(options.entropy_coef)) {
    return absl::InvalidArgumentError("PPO: entropy_coef is not finite");
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ObjectiveWiseGradients(const nn::Mlp& actor, const PpoMinibatch& batch,
                                    const Vector& weights, const PpoOptions& options,
                                    PpoWorkspace* workspace, PpoGradients* out) {
  if (absl::Status s = Validate(actor, batch, weights, options); !s.ok()) return s;
  const Eigen::Index b_count = batch.obs.cols();
  const Eigen::Index k_count = weights.size();
  const Scalar inv_b = 1.0 / static_cast<Scalar>(b_count);
  const Scalar eps = options.clip_epsilon;

  const Matrix logits = actor.Forward(batch.obs, &workspace->cache);  // actions x B
  const Matrix log_pi = nn::LogSoftmax(logits);

  // Advantages as used: per-objective z-score inside the minibatch (MAPPO) or raw.
  Matrix& adv = workspace->advantages;
  adv = batch.advantages;
  if (options.normalize_advantages) {
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const Scalar mean = adv.col(k).mean();
      adv.col(k).array() -= mean;
      const Scalar std =
          b_count > 1 ? std::sqrt(adv.col(k).squaredNorm() / static_cast<Scalar>(b_count - 1)) : 0.0;
      adv.col(k) /= std + options.advantage_eps;
    }
  }

  // upstream(:, b) = d ratio_b / d logits_b = ratio_b (onehot(a_b) - pi_b); coeffs(b, k) = c_bk.
  Matrix& upstream = workspace->upstream;
  Matrix& coeffs = workspace->coeffs;
  upstream = -log_pi.array().exp();
  coeffs.resize(b_count, k_count);
  PpoDiagnostics& diag = out->diagnostics;
  diag.surrogate = Vector::Zero(k_count);
  Scalar kl_sum = 0;
  int clipped = 0;
  for (Eigen::Index b = 0; b < b_count; ++b) {
    const int a = batch.actions[b];
    const Scalar log_ratio = log_pi(a, b) - batch.old_log_probs(b);
    const Scalar ratio = std::exp(log_ratio);
    const Scalar ratio_clipped = std::clamp(ratio, 1.0 - eps, 1.0 + eps);
    upstream(a, b) += 1.0;
    upstream.col(b) *= ratio;
    kl_sum += (ratio - 1.0) - log_ratio;
    if (std::abs(ratio - 1.0) > eps) ++clipped;
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const Scalar surr1 = ratio * adv(b, k);
      const Scalar surr2 = ratio_clipped * adv(b, k);
      diag.surrogate(k) += std::min(surr1, surr2) * inv_b;
      // The min picks the unclipped term: its gradient flows; the clipped term is constant.
      coeffs(b, k) = surr1 <= surr2 ? -weights(k) * inv_b * adv(b, k) : 0.0;
    }
  }
  diag.loss = -weights.cwiseProduct(diag.surrogate);
  diag.approx_kl = kl_sum * inv_b;
  diag.clip_fraction = static_cast<Scalar>(clipped) * inv_b;

  actor.BackwardWeighted(workspace->cache, upstream, coeffs, &out->objective_grads);

  const Vector entropy = nn::Entropy(logits);
  diag.entropy = entropy.mean();
  out->entropy_grad.setZero(actor.num_params());
  if (options.entropy_coef != 0) {
    // d(-c_ent mean_b H_b) / d logits.
    upstream = (-options.entropy_coef * inv_b) * nn::DEntropyDLogits(logits);
    actor.Backward(workspace->cache, upstream, &out->entropy_grad);
  }
  return absl::OkStatus();
}

absl::StatusOr<PpoGradients> ObjectiveWiseGradients(const nn::Mlp& actor, const PpoMinibatch& batch,
                                                    const Vector& weights,
                                                    const PpoOptions& options) {
  PpoWorkspace workspace;
  PpoGradients out;
  if (absl::Status s = ObjectiveWiseGradients(actor, batch, weights, options, &workspace, &out);
      !s.ok()) {
    return s;
  }
  return out;
}

}  // namespace scfl::rl
