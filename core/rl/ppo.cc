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


// The forward pass and everything of the clipped surrogate that does not need a backward pass:
// log pi, the advantages as used, upstream = d ratio / d logits, the c_bk and the diagnostics
// (entropy included), and the entropy's logits gradient when entropy_coef != 0.
// REQUIRES: Validate passed.
void Surrogate(const nn::Mlp& actor, const PpoMinibatch& batch, const Vector& weights,
               const PpoOptions& options, PpoWorkspace* ws, PpoDiagnostics* diag) {
  const Eigen::Index b_count = batch.obs.cols();
  const Eigen::Index k_count = weights.size();
  const Scalar inv_b = Scalar{1} / static_cast<Scalar>(b_count);
  const Scalar eps = static_cast<Scalar>(options.clip_epsilon);

  ws->logits = actor.Forward(batch.obs, &ws->cache);  // actions x B
  nn::LogSoftmax(ws->logits, &ws->log_pi, &ws->row_scratch);
  const Matrix& log_pi = ws->log_pi;

  // Advantages as used: per-objective z-score inside the minibatch (MAPPO) or raw.
  Matrix& adv = ws->advantages;
  adv = batch.advantages;
  if (options.normalize_advantages) {
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const Scalar mean = adv.col(k).mean();
      adv.col(k).array() -= mean;
      const Scalar std =
          b_count > 1 ? std::sqrt(adv.col(k).squaredNorm() / static_cast<Scalar>(b_count - 1)) : 0;
      adv.col(k) /= std + static_cast<Scalar>(options.advantage_eps);
    }
  }

  // upstream(:, b) = d ratio_b / d logits_b = ratio_b (onehot(a_b) - pi_b); coeffs(b, k) = c_bk.
  Matrix& upstream = ws->upstream;
  Matrix& coeffs = ws->coeffs;
  upstream = -log_pi.array().exp();
  coeffs.resize(b_count, k_count);
  diag->surrogate.setZero(k_count);
  Scalar kl_sum = 0;
  int clipped = 0;
  for (Eigen::Index b = 0; b < b_count; ++b) {
    const int a = batch.actions[b];
    const Scalar log_ratio = log_pi(a, b) - batch.old_log_probs(b);
    const Scalar ratio = std::exp(log_ratio);
    const Scalar ratio_clipped = std::clamp<Scalar>(ratio, 1 - eps, 1 + eps);
    upstream(a, b) += 1;
    upstream.col(b) *= ratio;
    kl_sum += (ratio - 1) - log_ratio;
    if (std::abs(ratio - 1) > eps) ++clipped;
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const Scalar surr1 = ratio * adv(b, k);
      const Scalar surr2 = ratio_clipped * adv(b, k);
      diag->surrogate(k) += std::min(surr1, surr2) * inv_b;
      // The min picks the unclipped term: its gradient flows; the clipped term is constant.
      coeffs(b, k) = surr1 <= surr2 ? -weights(k) * inv_b * adv(b, k) : Scalar{0};
    }
  }
  diag->loss.noalias() = -weights.cwiseProduct(diag->surrogate);
  diag->approx_kl = kl_sum * inv_b;
  diag->clip_fraction = static_cast<Scalar>(clipped) * inv_b;
  nn::EntropyFromLogSoftmax(log_pi, &ws->entropies);
  diag->entropy = ws->entropies.mean();
  if (options.entropy_coef != 0) {
    // d(-c_ent mean_b H_b) / d logits.
    nn::DEntropyDLogitsFromLogSoftmax(log_pi, ws->entropies, &ws->entropy_grad);
    ws->entropy_upstream = static_cast<Scalar>(-options.entropy_coef * inv_b) * ws->entropy_grad;
  } else {
    ws->entropy_upstream.setZero(ws->logits.rows(), ws->logits.cols());
  }
}

// Sum over layers of batch x (in_l + out_l): the per-sample Gram matrix's cost per sample pair.
Eigen::Index GramWidth(const nn::Mlp& actor) {
  Eigen::Index width = actor.spec().input + actor.spec().output;
  for (int h : actor.spec().hidden) width += 2 * h;
  return width;
}

}  // namespace

absl::Status ObjectiveWiseGradients(const nn::Mlp& actor, const PpoMinibatch& batch,
                                    const Vector& weights, const PpoOptions& options,
                                    PpoWorkspace* workspace, PpoGradients* out) {
  if (absl::Status s = Validate(actor, batch, weights, options); !s.ok()) return s;
  Surrogate(actor, batch, weights, options, workspace, &out->diagnostics);
  actor.BackwardWeighted(workspace->cache, workspace->upstream, workspace->coeffs,
                         &out->objective_grads);
  out->entropy_grad.setZero(actor.num_params());
  if (options.entropy_coef != 0) {
    actor.Backward(workspace->cache, workspace->entropy_upstream, &out->entropy_grad);
  }
  return absl::OkStatus();
}

absl::Status ObjectiveGram(const nn::Mlp& actor, const PpoMinibatch& batch, const Vector& weights,
                           const PpoOptions& options, PpoWorkspace* workspace, Matrix* gram,
                           PpoDiagnostics* diagnostics) {
  if (absl::Status s = Validate(actor, batch, weights, options); !s.ok()) return s;
  Surrogate(actor, batch, weights, options, workspace, diagnostics);
  const Eigen::Index b_count = batch.obs.cols();
  const Eigen::Index k_count = weights.size();
  // Per-sample Gram: ~B^2 GramWidth / 2 multiply-adds (symmetric products) plus one delta pass;
  // direct: K P B for the K weight gradients plus K(K+1)/2 P-vector dot products.
  if (b_count * GramWidth(actor) <= 2 * k_count * actor.num_params()) {
    actor.BackwardDeltas(workspace->upstream, &workspace->cache);
    actor.PerSampleGradientGram(&workspace->cache, &workspace->sample_gram);
    workspace->gram_left.noalias() = workspace->coeffs.transpose() * workspace->sample_gram;
    gram->noalias() = workspace->gram_left * workspace->coeffs;
  } else {
    actor.BackwardWeighted(workspace->cache, workspace->upstream, workspace->coeffs,
                           &workspace->objective_grads);
    const Matrix& g = workspace->objective_grads;
    gram->resize(k_count, k_count);
    for (Eigen::Index k = 0; k < k_count; ++k) {
      for (Eigen::Index j = k; j < k_count; ++j) {
        (*gram)(k, j) = (*gram)(j, k) = g.col(k).dot(g.col(j));
      }
    }
  }
  return absl::OkStatus();
}

void CombinedGradient(const nn::Mlp& actor, const Vector& coefficients, PpoWorkspace* workspace,
                      Vector* g) {
  PpoWorkspace& ws = *workspace;
  ws.sample_weights.noalias() = ws.coeffs * coefficients;  // B: sum_k coefficients_k c_bk
  // The upstream of g: per sample, sum_k coefficients_k c_bk d ratio_b / d logits_b + d L_H / d
  // logits_b.
  ws.combined_upstream = ws.entropy_upstream;
  ws.combined_upstream.noalias() += ws.upstream * ws.sample_weights.asDiagonal();
  g->setZero(actor.num_params());
  actor.Backward(ws.cache, ws.combined_upstream, g);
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
