// The ground base station of G-MAPPO (paper Algorithm 1, the "At GBS" lines; SPEC section 8): the
// class the FederationService hosts. It owns
//   - the global actor pi_theta (Adam, lr 1e-4), broadcast to the learners after every round;
//   - the multi-head critic V_phi(s ++ one-hot UAV id) -> K heads (Adam, lr 1e-3);
//   - the global GDPO statistics (eq. 17), merged from the learners' interval statistics;
//   - Stage 2 (cosine aggregation, eqs. 19-21, or FedAvg), the optional EWC penalty, and Stage 3
//     (eq. 22) applied to the Adam step actually taken;
//   - the anchor memory and the EWC tasks, extracted at every task end.
// What each stage does is read from the MethodSpec; nothing branches on a method's name.
//
// Every public method validates its inputs and returns InvalidArgument naming the field; on any
// error nothing is applied (Save() before == Save() after). Thread safety: none; the service
// serialises calls.
#ifndef SCFL_CORE_EXPERIMENT_GBS_SERVER_H_
#define SCFL_CORE_EXPERIMENT_GBS_SERVER_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/anchor_memory.h"
#include "core/align/client_update.h"
#include "core/align/ewc.h"
#include "core/align/gdpo.h"
#include "core/experiment/method.h"
#include "core/experiment/uav_learner.h"
#include "core/nn/adam.h"
#include "core/nn/mlp.h"
#include "core/nn/types.h"

namespace scfl::experiment {

// The memory of the global GDPO statistics (eq. 17) across intervals and tasks.
enum class GdpoMemory {
  kRunning,  // merged over the whole chain (the first build)
  kPerTask,  // reset at every EndTask: each task is normalised by its own rewards
  kEma,      // exponentially weighted: before each merge the old statistics are Decay()ed by
             // gdpo_ema_decay, so an interval merged `age` merges ago weighs beta^age
};

// Returns "running", "per_task" or "ema" (the config's names).
std::string_view ToString(GdpoMemory memory);

struct GbsServerOptions {
  int num_agents = 4;                           // N UAVs (client ids 0..N-1)
  int obs_dim = 0;                              // |o_i| (actor input)
  int state_dim = 0;                            // |s| (critic input without the one-hot id)
  int num_actions = 7;                          // |A|
  int num_objectives = 5;                       // K critic heads
  std::vector<int> actor_hidden = {128, 128};   // SPEC 8
  std::vector<int> critic_hidden = {128, 128};  // SPEC 8
  double actor_lr = 1e-4;                   // Adam of the global actor
  double critic_lr = 1e-3;                  // Adam of V_phi
  double gamma = 0.99;                      // discount
  double gae_lambda = 0.95;                 // GAE trace decay
  int critic_epochs = 5;                        // passes over an interval's N T samples
  int critic_minibatch = 64;                    // samples per critic Adam step
  double cosine_delta = 0.01;               // delta of eq. 20
  double soft_beta = 0.5;                   // Stage 3 soft projection strength, [0, 1]
                                                // (TemporalMode::kSoft only)
  GdpoMemory gdpo_memory = GdpoMemory::kRunning;  // memory of the global GDPO statistics
  double gdpo_ema_decay = 0.9;              // beta of kEma, in (0, 1] (unused otherwise)
  uint64_t seed = 0;                            // run seed: initial weights, critic minibatches
  int max_tasks = 0;                            // cap on the anchors / EWC tasks EndTask stores
                                                // (the chain's tasks; 0 = no cap)
  // SPEC 8's standard-recipe choices (docs/training.md, "Learning choices"). On by default, by
  // measurement (docs/learning.md): without observation normalisation the frozen policy does not
  // beat its untrained actor; with it, it does. false / 0 = the first build.
  bool normalize_observations = true;  // merge the learners' observation moments (obs_norm.h)
  double obs_clip = 10;                // the normaliser's clip (the frozen policy uses it), > 0
  // ValueNorm (MAPPO, Yu et al. 2022): the critic regresses the GAE returns standardised per head
  // with their running mean and variance over every interval so far; its outputs are
  // de-standardised into values for GAE.
  bool normalize_values = true;
  double actor_max_grad_norm = 0.5;   // clip |g| of the actor's loss gradient before Adam; 0 = off
  double critic_max_grad_norm = 0.5;  // the same for every critic minibatch gradient; 0 = off
  // training.rollout_envs: E env copies per interval (ComputeAdvantages takes E trajectories).
  int rollout_envs = 1;
};

// Returns OK or InvalidArgument naming the first bad field.
absl::Status Validate(const GbsServerOptions& options);

// What an agent reports of its interval and the GBS merges and broadcasts back (l. 8-9): the
// GDPO statistics of the raw rewards (eq. 17) and, with training.normalize_observations, the
// moments of the raw observations it acted on (core/experiment/obs_norm.h; 0 features when off).
struct IntervalStats {
  align::RewardStats rewards{0};
  align::RewardStats observations{0};
};

struct AdvantageSummary {
  std::vector<nn::Matrix> advantages;  // per agent (in id order) T x K, A_{i,k}(t)
  double value_loss_before = 0;    // vector value loss on the interval before the critic fit
  double value_loss_after = 0;     // ... and after it
  int critic_steps = 0;                // Adam steps taken on V_phi
  // Per head k, the critic's explained variance before the fit over the interval's N T samples:
  // 1 - Var(R_k - V_k) / Var(R_k) (R the GAE returns, V the values before the fit); 1 is a perfect
  // critic, 0 one no better than the mean return, < 0 worse. 0 when Var(R_k) == 0. K entries.
  nn::Vector explained_variance;
};

// Returns the explained variance per row of `returns` and `values` (both K x S, same shape,
// finite): 1 - Var(returns_k - values_k) / Var(returns_k), population variances over the S
// columns. 0 for a row with Var(returns_k) == 0: all entries equal, or a spread within rounding
// (Var <= (16 eps max(|returns_k|, |values_k|))^2); 0 everywhere when S == 0.
nn::Vector ExplainedVariance(const nn::Matrix& returns, const nn::Matrix& values);

// One federated round, as rounds.jsonl logs it. Per-client fields are in ascending id order.
struct RoundSummary {
  int64_t round = 0;                          // rounds applied before this one
  std::vector<int> client_ids;
  std::vector<double> weights;            // tilde omega_i (eq. 21) or 1/N (FedAvg)
  std::vector<double> cosines;            // cos(g_i, g_avg) (eq. 20); empty for FedAvg
  std::vector<double> client_grad_norms;  // |g_i|
  std::vector<int> conflicting_pairs;         // from the learners' diagnostics (empty if not given)
  std::vector<int> conflicts_resolved;        // applications of eq. 18 per client (idem)
  // The learners' minibatch diagnostics, per client (empty if not given, like conflicting_pairs):
  std::vector<double> entropies;          // mean policy entropy, nats
  std::vector<double> approx_kls;         // k3 estimate of KL(old || new), nats
  std::vector<double> clip_fractions;     // share of samples with |ratio - 1| > eps, [0, 1]
  std::vector<std::vector<double>> objective_grad_norms;  // |g_{i,k}| before Stage 1 (K, or 1)
  double g_agg_norm = 0;                  // |g_agg|, Stage 1+2 output
  double ewc_penalty = 0;                 // lambda/2 sum F (theta - theta*)^2 before the step
  double ewc_grad_norm = 0;               // |its gradient| (0 without EWC)
  double update_norm_before = 0;          // |u| = |dtheta| / lr before Stage 3
  double update_norm_after = 0;           // |u| after Stage 3 (the update applied)
  std::vector<double> anchor_norms;       // |a_j|
  std::vector<double> anchor_dot_before;  // a_j . u before Stage 3
  std::vector<double> anchor_dot_after;   // a_j . u applied (>= 0 up to rounding)
  int num_projections = 0;                    // Stage 3 projections (or active constraints)
  double step_norm = 0;                   // |dtheta| applied
};

struct RoundResult {
  nn::Vector actor_params;  // the new global actor, to broadcast
  RoundSummary summary;
};

struct TaskEndSummary {
  std::string task;
  bool anchor_stored = false;     // the method has Stage 3 and an anchor was added
  double anchor_norm = 0;     // |anchor| (as stored, float32)
  int anchor_rounds = 0;          // rounds averaged into it
  int num_anchors = 0;            // anchors in memory afterwards
  bool ewc_consolidated = false;  // the method has EWC and the task was consolidated
  int ewc_tasks = 0;              // consolidated tasks afterwards
  int64_t fisher_samples = 0;     // samples behind the Fisher
};

class GbsServer {
 public:
  // Returns a server with the actor and critic initialised from the streams "actor" and "critic"
  // of options.seed, zero Adam moments, empty statistics, no anchors. Errors (InvalidArgument):
  // bad options (soft_beta outside [0, 1] among them), a method whose learner kind is not kMappo.
  static absl::StatusOr<GbsServer> Create(const GbsServerOptions& options, const MethodSpec& method);

  const GbsServerOptions& options() const { return options_; }
  const MethodSpec& method() const { return method_; }
  const nn::Mlp& actor() const { return actor_; }
  const nn::Vector& actor_params() const { return actor_.params(); }
  const nn::Mlp& critic() const { return critic_; }
  const nn::Adam& actor_adam() const { return actor_adam_; }
  const align::RewardStats& global_stats() const { return global_stats_; }
  const align::AnchorMemory& anchors() const { return anchors_; }
  const align::Ewc& ewc() const { return ewc_; }
  int64_t num_rounds() const { return num_rounds_; }
  // Intervals whose advantages were computed (successful ComputeAdvantages calls).
  int64_t num_intervals() const { return num_critic_fits_; }

  // Merges the learners' interval statistics (in the order given) into the global GDPO statistics
  // and returns them (to broadcast for eq. 17). With gdpo_memory kEma the global statistics are
  // first Decay()ed by gdpo_ema_decay (their count becomes fractional). Errors: an entry with
  // K' != K.
  absl::StatusOr<align::RewardStats> MergeStats(const std::vector<align::RewardStats>& clients);
  // The same for the moments of the learners' raw observations (obs_norm.h): merged into the
  // running observation statistics and returned (to broadcast). Never reset or decayed (the
  // actor's input scale must not jump). Errors: normalize_observations off, an entry whose
  // dimension is not obs_dim, moments out of bounds (nothing applied then).
  absl::StatusOr<align::RewardStats> MergeObservationStats(
      const std::vector<align::RewardStats>& clients);
  // Both merges of one interval (MergeStats of the rewards and, with normalize_observations,
  // MergeObservationStats), all or nothing; returns the global statistics to broadcast
  // (observations: 0 features when off). Errors: those of the two merges; with normalisation off,
  // an entry whose observations are not empty.
  absl::StatusOr<IntervalStats> MergeInterval(const std::vector<IntervalStats>& clients);
  // The observation statistics merged so far (empty with normalize_observations off).
  const align::RewardStats& observation_stats() const { return obs_stats_; }
  // The running statistics of the critic's regression targets per head (ValueNorm; empty with
  // normalize_values off).
  const align::RewardStats& value_stats() const { return value_stats_; }

  // Returns every agent's vector advantages for one interval and fits the critic on it.
  // states: state_dim x (T + 1), column t = s(t), column T the bootstrap state after the last step;
  // rewards: N matrices (agent i at index i), each T x K normalised rewards; done: the episode
  // ended at the last step (no bootstrap). Values come from V_phi before the fit; the critic then
  // takes critic_epochs x ceil(N T / critic_minibatch) Adam steps on the value loss towards the
  // GAE returns (gamma, gae_lambda). Starts a new anchor-extraction interval.
  // With rollout_envs = E > 1 the interval is E trajectories of T steps (the env copies, in
  // lockstep): states is state_dim x E (T + 1), copy c's s(0..T) in columns c (T + 1) ..; every
  // rewards entry (and every advantages entry returned) is E T x K in the agent's storage order,
  // step t of copy c in row t E + c; GAE runs per copy, and the critic fits on the N E T samples
  // (agent-, then copy-, then step-major).
  // Errors (InvalidArgument): states with the wrong rows, fewer than 2 columns (2 E with copies) or
  // a NaN/Inf; rewards not N entries, an entry not T x K (E T x K) or with a NaN/Inf.
  absl::StatusOr<AdvantageSummary> ComputeAdvantages(const nn::Matrix& states,
                                                     const std::vector<nn::Matrix>& rewards,
                                                     bool done);
  // The same for the agents `ids` only (quorum and rejoin: the agents that answered; ascending,
  // distinct, in [0, N), at least one): rewards[j] is agent ids[j]'s and advantages come back in
  // that order. An absent agent contributes no sample to the critic's fit (the one-hot input
  // keeps every id). With ids = 0..N-1 this is the call above, bit for bit; an agent's advantages
  // do not depend on which others are present (values come from V_phi before the fit).
  // Errors (InvalidArgument): as above, and "ids" empty, unsorted, repeated or outside [0, N),
  // rewards not one per id.
  absl::StatusOr<AdvantageSummary> ComputeAdvantages(const nn::Matrix& states,
                                                     const std::vector<int>& ids,
                                                     const std::vector<nn::Matrix>& rewards,
                                                     bool done);

  // Applies one federated round and returns the new actor and its summary:
  // Stage 2 (cosine or FedAvg, clients sorted by id) -> g_agg; + the EWC penalty gradient when the
  // method has EWC; one Adam step dtheta; Stage 3 on u = -dtheta / lr against the anchors
  // (dtheta = -lr u'); theta <- theta + dtheta. `diagnostics` (optional; empty or one per update,
  // same ids) only feeds the summary. A client that sent nothing is simply absent.
  // Errors (InvalidArgument): no update, an id outside [0, N) or repeated, a gradient whose size
  // is not the actor's or with a NaN/Inf, diagnostics whose ids do not match the updates;
  // Internal if the step is not finite.
  absl::StatusOr<RoundResult> ApplyRound(const std::vector<align::ClientUpdate>& updates,
                                         const std::vector<LocalDiagnostics>& diagnostics = {});

  // Closes task `task`: with gdpo_memory kPerTask, empties the global GDPO statistics (the next
  // task is normalised by its own rewards); when the method has Stage 3, stores the anchor = the mean g_agg of the
  // rounds of the most recent interval that had rounds; when it has EWC, consolidates the task at
  // the current theta with the Fisher merged from `fishers` (the learners' FisherContribution()).
  // Errors: InvalidArgument for an empty task name, Fishers of the wrong size, or an anchor the
  // memory refuses (zero); FailedPrecondition when Stage 3 has no round to average or EWC gets no
  // Fisher sample, or when max_tasks anchors / EWC tasks are already stored. Nothing changes on
  // error.
  absl::StatusOr<TaskEndSummary> EndTask(std::string_view task,
                                         const std::vector<align::DiagonalFisher>& fishers = {});

  // Returns the whole state (actor, critic, both Adam states, statistics, anchors, EWC tasks,
  // counters and the interval's anchor accumulator) in the core/nn/serialize.h format.
  std::string Save() const;
  // Restores a state written by Save of a server with the same options' shapes and method; the
  // run seed is part of the state (options().seed becomes the checkpoint's), so the restored
  // server continues exactly as the saved one would have.
  // Errors: InvalidArgument on a malformed or mismatching checkpoint (nothing changes then).
  absl::Status Restore(std::string_view data);

 private:
  GbsServer(const GbsServerOptions& options, const MethodSpec& method, nn::Mlp actor,
            nn::Mlp critic);

  // Returns the critic input [s_t ; onehot(agent)] for every column of states.
  nn::Matrix CriticInput(const nn::Matrix& states, int agent) const;

  GbsServerOptions options_;
  MethodSpec method_;
  nn::Mlp actor_;
  nn::Mlp critic_;
  nn::Adam actor_adam_;
  nn::Adam critic_adam_;
  align::RewardStats global_stats_;
  align::RewardStats obs_stats_;    // observation moments (normalize_observations)
  align::RewardStats value_stats_;  // GAE-return moments per head (normalize_values)
  align::AnchorMemory anchors_;
  align::Ewc ewc_;
  int64_t num_rounds_ = 0;
  int64_t num_critic_fits_ = 0;  // seeds the critic minibatch stream of each fit
  // Anchor extraction: sum of g_agg over the rounds of the most recent interval with rounds.
  nn::Vector interval_g_sum_;
  int64_t interval_rounds_ = 0;
  bool interval_reset_pending_ = false;  // a new interval began; reset at its first round
  // ApplyRound's scratch (not state: never saved): the optimiser the round steps before it commits
  // (swapped with actor_adam_ on commit), the loss gradient with EWC's term and the step, kept so
  // that a round allocates no parameter vector but the new actor it returns.
  nn::Adam round_adam_;
  nn::Vector round_g_, round_dtheta_;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_GBS_SERVER_H_
