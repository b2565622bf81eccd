// The options of one run (a method on a task chain), as the config's keys set them
// (core/experiment/config.h), and the component options a run derives from them: one definition
// for the embedded run and the services, so that the same seed builds identical objects everywhere.
#ifndef SCFL_CORE_EXPERIMENT_RUN_OPTIONS_H_
#define SCFL_CORE_EXPERIMENT_RUN_OPTIONS_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "core/baselines/maddpg.h"
#include "core/env/network.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/uav_learner.h"
#include "core/rl/schedules.h"

namespace scfl::experiment {

struct RunOptions {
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
  double actor_lr = GbsServerOptions{}.actor_lr;          // Adam of the global actor
  double critic_lr = GbsServerOptions{}.critic_lr;        // Adam of V_phi
  double gamma = GbsServerOptions{}.gamma;                // discount
  double gae_lambda = GbsServerOptions{}.gae_lambda;      // GAE trace decay
  double cosine_delta = GbsServerOptions{}.cosine_delta;  // delta of eq. 20
  double soft_beta = GbsServerOptions{}.soft_beta;        // Stage 3 soft strength (scfl_soft)
  // The choices that change learning (SPEC 8; docs/training.md "Learning choices"). The defaults
  // are the first build's behaviour.
  bool normalize_advantages = true;             // per-minibatch, per-objective A normalisation
  GdpoMemory gdpo_memory = GbsServerOptions{}.gdpo_memory;        // eq. 17 statistics' memory
  double gdpo_ema_decay = GbsServerOptions{}.gdpo_ema_decay;  // beta of kEma, in (0, 1]
  rl::ScheduleHorizon schedule_horizon = rl::ScheduleHorizon::kRun;  // clip / entropy horizon
  double clip_floor = 0;                    // in [0, rl::kInitialClipEpsilon]
  double entropy_floor = 0;                 // >= 0
  // The standard recipe's details (SPEC 8; MAPPO, Huang et al. 2022, CleanRL), on by default
  // (false / 0 = the first build): running observation normalisation with federated statistics (obs_norm.h) clipped at
  // +-obs_clip, ValueNorm of the critic's targets, gradient-norm clipping (0 = off).
  bool normalize_observations = GbsServerOptions{}.normalize_observations;
  double obs_clip = GbsServerOptions{}.obs_clip;  // > 0
  bool normalize_values = GbsServerOptions{}.normalize_values;
  double actor_max_grad_norm = GbsServerOptions{}.actor_max_grad_norm;    // >= 0
  double critic_max_grad_norm = GbsServerOptions{}.critic_max_grad_norm;  // >= 0
  // training.rollout_envs: E env copies stepped in lockstep (MAPPO's parallel rollouts; SPEC 8),
  // each running its own chain episode with its own users, so that an interval holds E x interval
  // samples per UAV. The chain's episodes count over all copies (every phase's episodes and
  // checkpoint.every_episodes are multiples of E); the central planners run one copy
  // (RolloutCopies). 1 = one env, the first build.
  int rollout_envs = 1;                     // in [1, kMaxRolloutEnvs]
  double kmeans_altitude_m = 100.0;         // static K-means hover altitude (SPEC 8)
  baselines::FedMaddpgOptions maddpg;           // Fed-MADDPG; its sizes are set by the trainer
  // federation.quorum: the fewest present agents an interval's calls go on with (the loop, quorum
  // and rejoin); 0 = every agent (env.num_uavs: what the config resolves a missing key to).
  int quorum = 0;
};

inline constexpr int kMaxRolloutEnvs = 64;

// The quorum in effect: options.quorum, or env.num_uavs when it is 0.
int QuorumOf(const RunOptions& options);

// Returns OK or InvalidArgument naming the first bad value by its config key, e.g.
// "training.interval: must be > 0 (got 0)" (the config loader checks the same ranges first; this
// is the check of options built in code).
absl::Status Validate(const RunOptions& options);

// The component options a run builds from its RunOptions, one definition for the embedded run
// and the services (the same seed must build identical objects everywhere):
// UAV i's learner, the GBS, and Fed-MADDPG (the config's, with the swarm's sizes).
UavLearnerOptions LearnerOptionsOf(const RunOptions& options);
GbsServerOptions ServerOptionsOf(const RunOptions& options);
baselines::FedMaddpgOptions MaddpgOptionsOf(const RunOptions& options);

// The clip range and entropy weight of an interval's rounds, one definition for every mode: `episode` is the chain episode of the interval and `steps_done` the env
// steps taken over the chain so far, this interval's included (episodes take env.horizon steps).
//   schedule_horizon kRun:  progress = steps_done / (chain episodes x horizon), entropy episode =
//                           `episode` (the first build);
//   schedule_horizon kTask: progress = steps done in the episode's phase / (its episodes x
//                           horizon), entropy episode = the episode within its phase;
// then clip = max(clip_floor, 0.2 (1 - progress)), c_ent = max(entropy_floor, 0.05 x 0.99^e)
// (rl::Anneal). REQUIRES: 0 <= episode < chain.total_episodes().
rl::RoundSchedule ScheduleAt(const RunOptions& options, int episode, int64_t steps_done);

// The per-round options of a learner's ComputeUpdate with `schedule`, one definition for the
// embedded run and the learner service: the schedule, the config's objective weights and
// normalize_advantages.
UpdateOptions UpdateOptionsOf(const RunOptions& options, const rl::RoundSchedule& schedule);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_RUN_OPTIONS_H_
