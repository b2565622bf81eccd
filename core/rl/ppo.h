// The PPO clipped surrogate of G-MAPPO with OBJECTIVE-WISE gradients (paper Section IV-C, Stage 1;
// SPEC section 8). For a minibatch of B samples, K objectives with weights w and advantages A (B x K):
//   ratio_b = exp(log pi_theta(a_b | o_b) - log pi_old(a_b | o_b))
//   L_k     = -w_k * mean_b min(ratio_b A_bk, clip(ratio_b, 1 - eps, 1 + eps) A_bk)
// and the entropy bonus L_H = -c_ent * mean_b H(pi_theta(. | o_b)), returned separately because the
// caller adds it ONCE to the consolidated gradient g_i = sum_k g_{i,k} after the pairwise projection.
//
// Cost: one forward pass and one batched backward pass for all K objectives. dL_k/dlogits_b =
// c_bk * d ratio_b / d logits_b with the per-sample scalar c_bk = -w_k / B * A_bk on samples where the
// unclipped term is the minimum (0 where the clipped term is, since it is constant in theta), so
// Mlp::BackwardWeighted propagates d ratio / d logits once and forms each layer's K weight gradients.
// The entropy gradient takes one more ordinary backward pass (skipped when entropy_coef == 0).
// Measured (bench/ppo_bench.cc, PpoRound: B = 64, K = 5, 36 -> 128 -> 128 -> 7 tanh): ~0.52 ms CPU,
// two thirds of it in the K weight-gradient GEMMs (K * P * B multiply-adds, irreducible for K
// separate gradients); K separate backward passes take ~0.57 ms.
//
// The scalarised baselines (Fed-MAPPO, Fed-MAPPO w/ EWC) use K = 1, w = (1), A = sum_k w_k A_k.
#ifndef SCFL_CORE_RL_PPO_H_
#define SCFL_CORE_RL_PPO_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/nn/mlp.h"
#include "core/nn/types.h"

namespace scfl::rl {

struct PpoOptions {
  double clip_epsilon = 0.2;   // eps of clip(ratio, 1 - eps, 1 + eps); see ClipEpsilon()
  double entropy_coef = 0.05;  // c_ent of L_H = -c_ent * mean_b H_b; see EntropyCoefficient()
  // MAPPO-style per-objective advantage normalisation inside the minibatch:
  // A(:, k) <- (A(:, k) - mean_b A(:, k)) / (std_b A(:, k) + advantage_eps), std with the B - 1
  // (unbiased) denominator as torch.std; a minibatch of one sample gets zero advantages.
  bool normalize_advantages = true;
  double advantage_eps = 1e-8;
};

// One minibatch of one agent's transitions.
struct PpoMinibatch {
  nn::Matrix obs;               // obs_dim x B, one observation o_b per column
  std::vector<int> actions;     // B actions a_b
  nn::Vector old_log_probs;     // B, log pi_old(a_b | o_b) recorded when acting
  nn::Matrix advantages;        // B x K, A_bk: one GAE advantage per objective
};

struct PpoDiagnostics {
  nn::Scalar approx_kl = 0;      // mean_b (ratio_b - 1) - log ratio_b (k3 estimate of KL(old || new))
  nn::Scalar clip_fraction = 0;  // fraction of samples with |ratio_b - 1| > eps
  nn::Scalar entropy = 0;        // mean_b H_b
  nn::Vector surrogate;          // K: mean_b min(ratio_b A_bk, clip(ratio_b) A_bk) (A as used)
  nn::Vector loss;               // K: L_k = -w_k * surrogate_k
};

struct PpoGradients {
  nn::Matrix objective_grads;   // P x K, column k = dL_k / dtheta = g_{i,k}
  nn::Vector entropy_grad;      // P, dL_H / dtheta with L_H = -c_ent * mean_b H_b
  PpoDiagnostics diagnostics;
};

// Scratch reused across calls (activations, logits-space buffers). One per caller thread.
struct PpoWorkspace {
  nn::MlpCache cache;
  nn::Matrix logits;     // actions x B
  nn::Matrix log_pi;     // actions x B
  nn::Matrix upstream;   // actions x B, d ratio_b / d logits_b
  nn::Matrix coeffs;     // B x K, c_bk
  nn::Matrix advantages; // B x K, as used (normalised or not)
  nn::Matrix entropy_upstream;  // actions x B, d L_H / d logits (zero when entropy_coef == 0)
  nn::Matrix sample_gram;       // B x B, ObjectiveGram's per-sample gradient Gram matrix
  nn::Matrix objective_grads;   // P x K, ObjectiveGram's direct path only
  nn::Vector sample_weights;    // B, CombinedGradient's sum_k coefficients_k c_bk
  nn::Matrix combined_upstream; // actions x B, CombinedGradient's upstream
  nn::Matrix row_scratch;       // 1 x B, LogSoftmax's column reductions
  nn::Vector entropies;         // B, H_b
  nn::Matrix entropy_grad;      // actions x B, d H_b / d logits_b
  nn::Matrix gram_left;         // K x B, coeffs^T sample_gram (ObjectiveGram)
};

// Computes the objective-wise gradients of `actor` at its current parameters into *out, reusing the
// buffers of *out and *workspace (no allocation after the first call with the same shapes).
// Returns InvalidArgument (and leaves *out unspecified) when: obs.rows() != actor input size, B == 0,
// actions/old_log_probs/advantages do not have B rows, an action is outside [0, actor outputs),
// weights.size() != advantages.cols() or K == 0, any input is NaN/Inf, or clip_epsilon is not in
// [0, 1) or entropy_coef is not finite.
// REQUIRES: workspace != nullptr, out != nullptr.
absl::Status ObjectiveWiseGradients(const nn::Mlp& actor, const PpoMinibatch& batch,
                                    const nn::Vector& weights, const PpoOptions& options,
                                    PpoWorkspace* workspace, PpoGradients* out);

// Stage 1 without the K gradients, phase 1: the forward pass, the clipped-surrogate coefficients
// c_bk and the K x K Gram matrix gram(k, j) = g_{i,k} . g_{i,j} of the objective-wise gradients of
// ObjectiveWiseGradients, which are never formed. For the minibatches of the paper (B <= ~200) the
// Gram matrix comes from the per-sample gradient identity (Mlp::PerSampleGradientGram, O(B^2) per
// layer unit: gram = C^T M C, C = the B x K coefficients); for larger B, where K P B is cheaper, from
// the K gradients of one BackwardWeighted. Leaves in *workspace what CombinedGradient needs; fills
// *diagnostics as ObjectiveWiseGradients does. Errors: as ObjectiveWiseGradients.
// REQUIRES: workspace, gram, diagnostics != nullptr.
absl::Status ObjectiveGram(const nn::Mlp& actor, const PpoMinibatch& batch,
                           const nn::Vector& weights, const PpoOptions& options,
                           PpoWorkspace* workspace, nn::Matrix* gram, PpoDiagnostics* diagnostics);

// Phase 2: writes into *g the consolidated gradient sum_k coefficients(k) g_{i,k} + dL_H/dtheta
// (Stage 1's coefficients, the entropy gradient once) with ONE backward pass: backprop is linear in
// the upstream, so the upstream is sum_k coefficients(k) c_bk d ratio_b / d logits_b + dL_H/dlogits_b.
// REQUIRES: ObjectiveGram succeeded on *workspace with the same actor (unchanged since), and
// coefficients.size() == K; g != nullptr.
void CombinedGradient(const nn::Mlp& actor, const nn::Vector& coefficients, PpoWorkspace* workspace,
                      nn::Vector* g);

// Convenience form of the above with fresh buffers. Returns the gradients or InvalidArgument as above.
absl::StatusOr<PpoGradients> ObjectiveWiseGradients(const nn::Mlp& actor, const PpoMinibatch& batch,
                                                    const nn::Vector& weights,
                                                    const PpoOptions& options);

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_PPO_H_
