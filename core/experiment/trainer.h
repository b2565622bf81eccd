// The embedded trainer: one method on one task chain, with the env, N UavLearners and one GbsServer
// called directly in one process (ARCHITECTURE principle 3, the embedded default; paper Algorithm
// 1 and SPEC section 8). The services run the same classes over gRPC.
//
// G-MAPPO methods (learner kind kMappo): every `interval` steps (and at an episode end) the
// learners report their interval reward statistics, the GBS merges them, the learners z-score their
// rewards with the global statistics (eq. 17), the GBS fits the critic and returns the vector
// advantages; then `epochs` passes, each over a fresh permutation of the interval cut into
// minibatches of `minibatch`: every (epoch, minibatch) is one federated round (upload g_i, Stage 2,
// Stage 3, update, broadcast). The clip range anneals linearly to 0 and the entropy weight is
// 0.05 x 0.99^episode, over the run or each task and with floors (ScheduleAt). At the last
// episode of every phase the GBS closes the task (anchor for Stage 3, Fisher for EWC). Episode ends are time limits: the critic bootstraps from
// the final state.
// Fed-MADDPG (kMaddpg): one FedMaddpg update per step on the scalarised normalised team reward.
// Static K-means (kStaticKmeans): k-means++ targets at every reset, then fly there and hover.
//
// Randomness: the env's own streams (EpisodeSeed), and streams "agent" / "stage1" / "minibatch"
// (child i per UAV), "critic" and "actor" (the GBS), "maddpg", "kmeans" of the run seed: two runs
// with the same options give identical rows.
#ifndef SCFL_CORE_EXPERIMENT_TRAINER_H_
#define SCFL_CORE_EXPERIMENT_TRAINER_H_

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/baselines/maddpg.h"
#include "core/env/network.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"
#include "core/rl/schedules.h"

namespace scfl::experiment {

struct TrainerOptions {
  env::SwarmConfig env;                         // the swarm (N, horizon, rewards' w, ...)
  env::TaskChain chain;                         // phases in order
  uint64_t seed = 0;                            // run seed
  int interval = 50;                            // aggregation interval, steps
  int epochs = 10;                              // PPO epochs per interval
  int minibatch = 64;                           // samples per minibatch (= per round)
  std::vector<int> actor_hidden = {128, 128};   // SPEC 8
  std::vector<int> critic_hidden = {128, 128};  // SPEC 8
  int critic_epochs = 5;                        // critic passes per interval
  int critic_minibatch = 64;                    // critic samples per Adam step
  // The GBS hyperparameters (paper Table II), passed to GbsServerOptions; defaults are its own.
  nn::Scalar actor_lr = GbsServerOptions{}.actor_lr;          // Adam of the global actor
  nn::Scalar critic_lr = GbsServerOptions{}.critic_lr;        // Adam of V_phi
  nn::Scalar gamma = GbsServerOptions{}.gamma;                // discount
  nn::Scalar gae_lambda = GbsServerOptions{}.gae_lambda;      // GAE trace decay
  nn::Scalar cosine_delta = GbsServerOptions{}.cosine_delta;  // delta of eq. 20
  nn::Scalar soft_beta = GbsServerOptions{}.soft_beta;        // Stage 3 soft strength (scfl_soft)
  // The choices that change learning (SPEC 8; docs/training.md "Learning choices"). The defaults
  // are the first build's behaviour.
  bool normalize_advantages = true;             // per-minibatch, per-objective A normalisation
  GdpoMemory gdpo_memory = GbsServerOptions{}.gdpo_memory;        // eq. 17 statistics' memory
  nn::Scalar gdpo_ema_decay = GbsServerOptions{}.gdpo_ema_decay;  // beta of kEma, in (0, 1]
  rl::ScheduleHorizon schedule_horizon = rl::ScheduleHorizon::kRun;  // clip / entropy horizon
  nn::Scalar clip_floor = 0;                    // in [0, rl::kInitialClipEpsilon]
  nn::Scalar entropy_floor = 0;                 // >= 0
  nn::Scalar kmeans_altitude_m = 100.0;         // static K-means hover altitude (SPEC 8)
  baselines::FedMaddpgOptions maddpg;           // Fed-MADDPG; its sizes are set by the trainer
};

// Returns OK or InvalidArgument naming the first bad field.
absl::Status Validate(const TrainerOptions& options);

// The component options a run builds from its TrainerOptions, one definition for the Trainer and
// the services (the same seed must build identical objects everywhere):
// UAV i's learner, the GBS, and Fed-MADDPG (the config's, with the swarm's sizes).
UavLearnerOptions LearnerOptionsOf(const TrainerOptions& options);
GbsServerOptions ServerOptionsOf(const TrainerOptions& options);
baselines::FedMaddpgOptions MaddpgOptionsOf(const TrainerOptions& options);

// The clip range and entropy weight of an interval's rounds, one definition for the Trainer and
// the platform driver: `episode` is the chain episode of the interval and `steps_done` the env
// steps taken over the chain so far, this interval's included (episodes take env.horizon steps).
//   schedule_horizon kRun:  progress = steps_done / (chain episodes x horizon), entropy episode =
//                           `episode` (the first build);
//   schedule_horizon kTask: progress = steps done in the episode's phase / (its episodes x
//                           horizon), entropy episode = the episode within its phase;
// then clip = max(clip_floor, 0.2 (1 - progress)), c_ent = max(entropy_floor, 0.05 x 0.99^e)
// (rl::Anneal). REQUIRES: 0 <= episode < chain.total_episodes().
rl::RoundSchedule ScheduleAt(const TrainerOptions& options, int episode, int64_t steps_done);

// The per-round options of a learner's ComputeUpdate with `schedule`, one definition for the
// Trainer and the learner service: the schedule, the config's objective weights and
// normalize_advantages.
UpdateOptions UpdateOptionsOf(const TrainerOptions& options, const rl::RoundSchedule& schedule);

class Trainer {
 public:
  // Returns a trainer for `method` on options.chain, or InvalidArgument for bad options.
  static absl::StatusOr<Trainer> Create(const TrainerOptions& options, const MethodSpec& method);

  // Called after every federated round with the chain episode and the round's summary.
  void set_round_observer(std::function<void(int episode, const RoundSummary&)> observer) {
    round_observer_ = std::move(observer);
  }

  // Runs the whole chain and returns one row per episode. Errors: any component's error (a bug or
  // a diverged run), with what failed.
  absl::StatusOr<std::vector<EpisodeRow>> Run();

  const TrainerOptions& options() const { return options_; }
  const MethodSpec& method() const { return method_; }
  // The GBS of a G-MAPPO method (nullptr for the others), e.g. to checkpoint it.
  const GbsServer* server() const { return server_ ? &*server_ : nullptr; }

 private:
  Trainer(const TrainerOptions& options, const MethodSpec& method, env::SwarmEnv env);

  absl::Status RunMappoEpisode(int episode, EpisodeRow* row);
  absl::Status RunMaddpgEpisode(int episode, EpisodeRow* row);
  absl::Status RunKmeansEpisode(int episode, EpisodeRow* row);
  // One aggregation boundary of G-MAPPO: statistics, advantages, epochs x minibatch rounds, and
  // the task end when `end_task`.
  absl::Status Federate(const nn::Matrix& states, int episode, bool end_task, EpisodeRow* row);

  TrainerOptions options_;
  MethodSpec method_;
  env::SwarmEnv env_;
  std::optional<GbsServer> server_;
  std::vector<UavLearner> learners_;
  std::vector<Rng> act_rngs_, stage1_rngs_, minibatch_rngs_;
  std::optional<baselines::FedMaddpg> maddpg_;
  align::RewardStats maddpg_stats_;
  Rng maddpg_rng_, kmeans_rng_;
  int64_t steps_done_ = 0;  // over the chain, for the clip schedule (ScheduleAt)
  std::function<void(int, const RoundSummary&)> round_observer_;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_TRAINER_H_
