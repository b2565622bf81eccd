// One UAV agent of G-MAPPO (paper Algorithm 1, the per-UAV loops; SPEC section 8): the class the
// LearnerService hosts. It holds its copy of the global actor pi_theta, acts on its local
// observation, stores its transitions with the RAW reward vectors, and at an aggregation boundary
//   1. reports the statistics of its un-normalised interval rewards (LocalRewardStats),
//   2. z-scores them with the merged global statistics from the GBS (NormalisedRewards, eq. 17),
//   3. given the GBS's advantages, computes the one gradient g_i it uploads for a federated round
//      (ComputeUpdate: objective-wise PPO gradients scaled by w_k, then Stage 1 as the method says).
// Observations never leave the learner; only statistics, normalised rewards and g_i do.
//
// Thread safety: none, not even for concurrent const calls (ComputeUpdate reuses scratch buffers);
// one owner drives it. Every method validates its inputs and, on error,
// returns InvalidArgument naming the field and changes nothing.
#ifndef SCFL_CORE_EXPERIMENT_UAV_LEARNER_H_
#define SCFL_CORE_EXPERIMENT_UAV_LEARNER_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/client_update.h"
#include "core/align/ewc.h"
#include "core/align/gdpo.h"
#include "core/common/random.h"
#include "core/experiment/method.h"
#include "core/nn/mlp.h"
#include "core/nn/types.h"
#include "core/rl/ppo.h"
#include "core/rl/rollout_buffer.h"

namespace scfl::experiment {

struct UavLearnerOptions {
  int obs_dim = 0;                             // |o_i|
  int num_actions = 7;                         // |A| (SPEC 5)
  int num_objectives = 5;                      // K (SPEC 6)
  std::vector<int> actor_hidden = {128, 128};  // SPEC 8
};

// Returns OK or InvalidArgument naming the first bad field.
absl::Status Validate(const UavLearnerOptions& options);

// What Act returns.
struct Action {
  int action = 0;            // a_i(t)
  nn::Scalar log_prob = 0;   // log pi_theta(a_i(t) | o_i(t)) under the actor that acted
};

// The per-round hyperparameters (annealed by the caller: rl::ClipEpsilon, rl::EntropyCoefficient).
struct UpdateOptions {
  double clip_epsilon = 0.2;     // eps of the clipped surrogate, in [0, 1)
  double entropy_coef = 0.05;    // c_ent, finite
  nn::Vector weights;                // w (K): the objective weights of SwarmConfig.reward
  bool normalize_advantages = true;  // per-objective minibatch normalisation (rl::PpoOptions)
};

// What a learner reports with its upload (logged per round in rounds.jsonl).
struct LocalDiagnostics {
  int client_id = 0;
  int conflicting_pairs = 0;   // pairs {k, j} with g_k . g_j < 0 before Stage 1
  int conflicts_resolved = 0;  // applications of eq. 18 (0 for the weighted sum)
  // Diagnostics are reported in double (computed in the networks' float32).
  double grad_norm = 0;    // |g_i| (uploaded, entropy gradient included)
  Eigen::VectorXd objective_grad_norms;  // |g_{i,k}| before Stage 1 (K, or 1 when scalarised)
  double entropy = 0;           // mean_b H(pi(.|o_b))
  double approx_kl = 0;         // k3 estimate of KL(old || new) on the minibatch
  double clip_fraction = 0;     // share of samples with |ratio - 1| > eps
  int num_samples = 0;              // B
};

struct LearnerUpdate {
  align::ClientUpdate upload;  // client_id, g_i, num_samples = B
  LocalDiagnostics diagnostics;
};

class UavLearner {
 public:
  // Returns learner `id` with a copy of the global actor `actor_params` and an empty interval.
  // Errors (InvalidArgument): id < 0, bad options, a method whose learner kind is not kMappo,
  // actor_params of the wrong size or with a NaN/Inf entry.
  static absl::StatusOr<UavLearner> Create(int id, const UavLearnerOptions& options,
                                           const MethodSpec& method,
                                           const nn::Vector& actor_params);

  int id() const { return id_; }
  const UavLearnerOptions& options() const { return options_; }
  const MethodSpec& method() const { return method_; }
  const nn::Mlp& actor() const { return actor_; }
  const rl::RolloutBuffer& buffer() const { return buffer_; }
  // Returns T, the steps stored in the current interval.
  int num_steps() const { return buffer_.size(); }

  // Returns an action for observation `obs`: a sample of pi_theta(. | obs) (one rng.Uniform()
  // draw) or, when greedy, its argmax (no draw), with its log-probability.
  // Errors: obs.size() != obs_dim or a NaN/Inf entry.
  absl::StatusOr<Action> Act(const Eigen::Ref<const nn::Vector>& obs, bool greedy, Rng& rng) const;
  // The same for the C observations in the columns of `obs` (obs_dim x C, the env copies of
  // training.rollout_envs) through one batched forward: actions[c] for column c, drawn in column
  // order. One column gives Act's result bit for bit. Errors: as Act (nothing drawn then).
  absl::Status ActBatch(const Eigen::Ref<const nn::Matrix>& obs, bool greedy, Rng& rng,
                        std::vector<Action>* actions) const;

  // Stores one transition of the current interval (paper Algorithm 1, "store transition locally").
  // Errors: obs or reward of the wrong size, action outside [0, num_actions), a NaN/Inf value.
  absl::Status Store(const Eigen::Ref<const nn::Vector>& obs, int action, nn::Scalar log_prob,
                     const Eigen::Ref<const nn::Vector>& raw_reward, bool done = false);

  // Returns the statistics (count, mean, M2) of the interval's RAW reward vectors (empty when no
  // step is stored); the GBS merges them across learners.
  align::RewardStats LocalRewardStats() const;

  // Returns the interval's rewards z-scored with the merged global statistics (eq. 17), T x K.
  // Errors: InvalidArgument when global has K' != K objectives; FailedPrecondition when global is
  // empty or the interval holds no step.
  absl::StatusOr<nn::Matrix> NormalisedRewards(const align::RewardStats& global) const;

  // Returns the gradient g_i of one federated round on the interval samples `minibatch` (all T
  // steps when empty), given the GBS's advantages (T x K) for this learner:
  //   vector methods:     g_{i,k} = dL_k/dtheta with L_k = -w_k surrogate(A_k), k = 1..K, then
  //                       Stage 1 (eq. 18 pairwise projection, fresh order from rng) or the plain
  //                       sum, as method().local says;
  //   scalarised methods: one gradient with A = sum_k w_k A_k (K = 1);
  // and the entropy bonus gradient added once. Does not change the learner.
  // Errors (InvalidArgument): advantages not T x K or non-finite, an index outside [0, T),
  // weights not K finite values, clip_epsilon outside [0, 1), a non-finite entropy_coef;
  // FailedPrecondition when the interval holds no step.
  absl::StatusOr<LearnerUpdate> ComputeUpdate(const nn::Matrix& advantages,
                                              const std::vector<int>& minibatch,
                                              const UpdateOptions& options, Rng& rng) const;

  // Returns this learner's contribution to the EWC diagonal Fisher: one sample per stored step,
  // the squared gradient of log pi_theta(a_t | o_t) at the current actor (SPEC 8).
  // Errors: FailedPrecondition when the interval holds no step.
  absl::StatusOr<align::DiagonalFisher> FisherContribution() const;

  // Replaces the actor parameters with the broadcast global actor.
  // Errors: wrong size or a NaN/Inf entry (nothing changes then).
  absl::Status SetActor(const nn::Vector& params);

  // Forgets the interval's transitions (after its last round).
  void ClearInterval() { buffer_.Clear(); }

  // Returns the learner's whole state (id, shapes, actor, interval transitions) in the
  // core/nn/serialize.h format; Restore reproduces it bit-exactly.
  std::string Save() const;
  // Restores a state written by Save of a learner with the same id and options. Errors:
  // InvalidArgument on a malformed or mismatching checkpoint (nothing changes then).
  absl::Status Restore(std::string_view data);

 private:
  UavLearner(int id, const UavLearnerOptions& options, const MethodSpec& method, nn::Mlp actor);
  // Act's forward and draws on the observations in act_.obs, one action per column into out[c].
  void ActOnBuffer(bool greedy, Rng& rng, Action* out) const;

  int id_;
  UavLearnerOptions options_;
  MethodSpec method_;
  nn::Mlp actor_;
  rl::RolloutBuffer buffer_;
  // Scratch of ComputeUpdate, reused so that a round allocates no P x K matrix (not state: never
  // checkpointed; the reason const methods are not thread-safe either).
  mutable rl::PpoWorkspace ppo_workspace_;
  mutable nn::Matrix objective_gram_;  // K x K, g_{i,k} . g_{i,j} of the last ComputeUpdate
  // Act's buffers (the observation as a 1-column batch, the forward cache, the sampling and
  // log-softmax scratch), reused every step.
  struct ActBuffers {
    nn::Matrix obs, log_p, scratch;
    nn::MlpCache cache;
    nn::Vector p;
  };
  mutable ActBuffers act_;
  // ComputeUpdate's buffers beyond the PPO workspace: the minibatch, the step indices of an empty
  // minibatch, and a scalarised method's advantages and unit weight.
  struct UpdateBuffers {
    rl::PpoMinibatch batch;
    std::vector<int> all_steps;
    nn::Matrix scalarised;
    nn::Vector one;
    rl::PpoDiagnostics ppo_diag;    // the round's PPO diagnostics
    align::ConflictSummary stage1;  // the round's Stage 1
  };
  mutable UpdateBuffers update_;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_UAV_LEARNER_H_
