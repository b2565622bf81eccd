// One UAV's G-MAPPO agent over a whole run (paper Algorithm 1, the per-UAV lines; SPEC section 8):
// a UavLearner plus the session state a run needs around it, in one class that the embedded run
// and the LearnerService both host:
//   - the random streams of UAV i, Rng::Stream(seed, NAME).Child(i) with NAME
//       "agent"      the actions (Act),
//       "stage1"     the Stage 1 projection order (ComputeUpdate),
//       "minibatch"  the permutation of each epoch (rl::MinibatchIndices);
//   - the pending action (o, a, log pi) waiting for its raw reward;
//   - the interval's round state: advantages, round options, the current epoch's minibatches.
//
// Protocol, per aggregation interval:
//   Step(no feedback, o(0)) -> a(0); Step(r(0), o(1)) -> a(1); ...; Step(r(T-1), no observation);
//   LocalRewardStats; NormalisedRewards(global); SetAdvantages(T x K, schedule, minibatch) ->
//   num_batches; ComputeUpdate(epoch, batch) for epoch 0..E-1 and batch 0..num_batches-1 in order,
//   each followed by SetActor(the new global actor) (or with it: ComputeUpdate may take the actor
//   of the previous round first); [FisherContribution]; EndInterval.
//
// Errors: FailedPrecondition out of order (feedback with no action pending, an observation while
// an action waits for its feedback, feedback while the interval's advantages are set,
// SetAdvantages with no step, ComputeUpdate before SetAdvantages); InvalidArgument naming the
// field for a bad value; FailedPrecondition for feedback beyond training.interval transitions in
// one interval (the buffer's cap). A refused call changes nothing (random streams included).
// Thread safety: none; one owner drives it (the service locks around it).
#ifndef SCFL_CORE_EXPERIMENT_AGENT_H_
#define SCFL_CORE_EXPERIMENT_AGENT_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/random.h"
#include "core/experiment/method.h"
#include "core/experiment/obs_norm.h"
#include "core/experiment/uav_learner.h"
#include "core/nn/types.h"
#include "core/rl/schedules.h"

namespace scfl::experiment {

struct RunOptions;

class UavAgent {
 public:
  // UAV `id` of a run with `options` and the G-MAPPO `method`, holding the global actor
  // `actor_params`. Errors: InvalidArgument for id outside [0, N), actor_params of the wrong size
  // or non-finite, a method whose learner kind is not kMappo.
  static absl::StatusOr<UavAgent> Create(int id, const RunOptions& options,
                                         const MethodSpec& method, const nn::Vector& actor_params);

  // First the feedback of the pending action (when `raw_reward` is given: K raw rewards, stored
  // with `done`), then the action on `obs` (when given: obs_dim values; greedy or sampled), which
  // stays pending. Returns the action when `obs` is given. Errors: neither given; see above;
  // FailedPrecondition with copies() > 1 (StepCopies).
  absl::StatusOr<std::optional<Action>> Step(const nn::Vector* raw_reward, bool done,
                                             const nn::Vector* obs, bool greedy);
  // The same for the E = copies() env copies of training.rollout_envs at once, in lockstep:
  // `raw_rewards` K x E (copy c's feedback in column c), `obs` obs_dim x E, acted on through one
  // batched forward (the draws in copy order); the E transitions of a step are stored in copy
  // order, so the interval's step t of copy c is sample t E + c (the layout
  // GbsServer::ComputeAdvantages takes). Returns the E actions (valid until the next call) when
  // `obs` is given, else nullptr. With E = 1 this is Step, bit for bit. Errors: as Step, and
  // matrices of the wrong shape; a refused call changes nothing.
  absl::StatusOr<const std::vector<Action>*> StepCopies(const nn::Matrix* raw_rewards, bool done,
                                                        const nn::Matrix* obs, bool greedy);
  // E, the env copies the agent acts in (training.rollout_envs).
  int copies() const { return copies_; }

  // The interval's raw-reward statistics (GDPO, eq. 17) and the rewards z-scored with the merged
  // global ones. NormalisedRewards errors: `global` empty or of the wrong K; no step stored.
  align::RewardStats LocalRewardStats() const { return learner_.LocalRewardStats(); }
  absl::StatusOr<nn::Matrix> NormalisedRewards(const align::RewardStats& global) const;

  // Observation normalisation (training.normalize_observations; core/experiment/obs_norm.h). The
  // agent acts on, and stores, its observations normalised with the GBS's merged statistics of
  // the previous intervals; LocalObservationStats are the moments of the RAW observations it acted
  // on in this interval (0 features when normalisation is off), SetObservationStats takes the
  // merged ones for the next interval. Errors: normalisation off, statistics of another size.
  bool normalizes_observations() const { return normalize_observations_; }
  align::RewardStats LocalObservationStats() const;
  absl::Status SetObservationStats(const align::RewardStats& global);
  const ObsNormalizer& obs_normalizer() const { return obs_norm_; }

  // Stores the interval's T x K advantages and the round hyperparameters (the config's weights and
  // training.normalize_advantages with `schedule`: UpdateOptionsOf); the next ComputeUpdate starts
  // epoch 0. Returns num_batches = ceil(T / minibatch). Errors: "advantages" not T x K or
  // non-finite, "clip_epsilon" outside [0, 1), "entropy_coef" non-finite, "minibatch" <= 0;
  // FailedPrecondition with no step stored.
  absl::StatusOr<int> SetAdvantages(const nn::Matrix& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch);

  // The gradient of minibatch `batch` of epoch `epoch`: epoch == current + 1 with batch 0 starts an
  // epoch (a fresh permutation from the "minibatch" stream; the first call after SetAdvantages is
  // epoch 0 batch 0); otherwise epoch == current and batch in [0, num_batches). With `actor`, the
  // actor is first replaced by it (the previous round's broadcast). Errors: InvalidArgument naming
  // "epoch" or "batch" for any other pair, "actor_params" of a bad actor; FailedPrecondition
  // before SetAdvantages.
  absl::StatusOr<LearnerUpdate> ComputeUpdate(int epoch, int batch, const nn::Vector* actor);

  // Errors: "actor_params" of the wrong size or non-finite.
  absl::Status SetActor(const nn::Vector& actor);
  // The interval's EWC Fisher contribution. FailedPrecondition with no step.
  absl::StatusOr<align::DiagonalFisher> FisherContribution() const;
  // Forgets the interval's transitions and advantages (an action still pending stays pending).
  void EndInterval();

  // The agent's state between two intervals, for a resumed run (core/experiment/resume.h): the
  // learner (UavLearner::Save: actor, empty interval), the three random streams and the counters.
  // FailedPrecondition with an action pending or the interval's advantages set.
  absl::StatusOr<std::string> SaveState() const;
  // Restores a SaveState of the agent with the same id and options. InvalidArgument on malformed
  // or mismatching bytes (nothing changes then).
  absl::Status RestoreState(std::string_view data);

  int id() const { return learner_.id(); }
  const UavLearner& learner() const { return learner_; }
  int obs_dim() const { return learner_.options().obs_dim; }
  int num_params() const { return static_cast<int>(learner_.actor().num_params()); }
  int num_steps() const { return learner_.num_steps(); }
  int64_t actions() const { return actions_; }
  int64_t updates() const { return updates_; }

 private:
  struct Pending {  // the last actions (one per copy), waiting for their raw rewards
    nn::Matrix obs;  // obs_dim x E, as acted on (normalised with normalize_observations)
    std::vector<Action> actions;
  };
  struct Round {  // the interval's advantages and the current epoch
    nn::Matrix advantages;  // T x K
    UpdateOptions options;
    int minibatch = 0;
    int num_batches = 0;
    int epoch = -1;                         // -1: no ComputeUpdate yet
    std::vector<std::vector<int>> batches;  // the current epoch's minibatches
  };

  UavAgent(UavLearner learner, nn::Vector weights, bool normalize_advantages, uint64_t seed,
           int copies, int max_interval_steps, bool normalize_observations, double obs_clip);

  UavLearner learner_;
  nn::Vector weights_;         // env.reward.weights
  bool normalize_advantages_;  // training.normalize_advantages
  int copies_;                 // training.rollout_envs
  int max_interval_steps_;     // E x training.interval: the most transitions an interval holds
  bool normalize_observations_;  // training.normalize_observations
  ObsNormalizer obs_norm_;       // the merged statistics it normalises with
  Eigen::MatrixXd interval_raw_obs_;  // obs_dim x capacity: the interval's raw observations
  int interval_obs_count_ = 0;        // columns of interval_raw_obs_ in use
  nn::Matrix normed_obs_;             // StepCopies' normalised observations (kept storage)
  std::vector<Action> acted_;         // StepCopies' new actions, before they become pending
  nn::Matrix one_reward_, one_obs_;   // Step's vectors as 1-column matrices (kept storage)
  Rng act_rng_, stage1_rng_, minibatch_rng_;
  // The action awaiting its feedback: pending_ when has_pending_. Kept (not destroyed) between
  // actions so that its observation's storage is reused every step.
  Pending pending_;
  bool has_pending_ = false;
  // ComputeUpdate's scratch for a new epoch's minibatches (committed by a swap with
  // round_->batches) and their permutation: not state.
  std::vector<std::vector<int>> next_batches_;
  std::vector<int> perm_;
  std::optional<Round> round_;
  int64_t actions_ = 0;
  int64_t updates_ = 0;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_AGENT_H_
