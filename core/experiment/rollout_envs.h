// The env copies of one run (training.rollout_envs, MAPPO's parallel rollouts; SPEC 8): E
// SwarmEnvs stepped in lockstep, copy c running chain episode e + c of the group that starts at
// chain episode e, each started the way every run starts an episode (StartEpisode: its users from
// EpisodeSeed(seed, e + c)). So copy c is, step for step, the single env that runs episode e + c.
// One definition for the embedded run (core/experiment/embedded.cc) and the env service
// (services/env): both modes step the same copies.
#ifndef SCFL_CORE_EXPERIMENT_ROLLOUT_ENVS_H_
#define SCFL_CORE_EXPERIMENT_ROLLOUT_ENVS_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/env/swarm_env.h"
#include "core/experiment/method.h"
#include "core/experiment/run_options.h"

namespace scfl::experiment {

// The copies a run of `method` steps: training.rollout_envs for the G-MAPPO methods, 1 for the
// central planners (Fed-MADDPG and K-means run the chain's episodes one at a time: the same
// episodes, the same env-step budget).
int RolloutCopies(const RunOptions& options, const MethodSpec& method);

class RolloutEnvs {
 public:
  // RolloutCopies(options, method) copies of the run's swarm. Errors: InvalidArgument for a bad
  // env config.
  static absl::StatusOr<RolloutEnvs> Create(const RunOptions& options, const MethodSpec& method);

  int copies() const { return static_cast<int>(envs_.size()); }
  // The group whose episodes run now (its first chain episode; -1 before Reset).
  int first_episode() const { return first_episode_; }
  const env::SwarmEnv& env(int copy) const { return envs_[copy]; }
  // The step of every copy (the same, in lockstep).
  int t() const { return envs_[0].t(); }

  // Starts the group of chain episodes first_episode .. first_episode + E - 1, copy c on
  // first_episode + c. Errors: InvalidArgument for a first episode that is not a multiple of E or
  // a group beyond the chain (nothing changes then); the env's errors.
  absl::Status Reset(int first_episode);
  // Steps every copy: actions holds E x N actions, copy c's N in [c N, (c + 1) N). Validated for
  // every copy before any copy moves (InvalidArgument, nothing changes then); FailedPrecondition
  // before Reset or after the episodes ended.
  absl::Status Step(const std::vector<int>& actions);

 private:
  RolloutEnvs(const RunOptions& options, const MethodSpec& method, std::vector<env::SwarmEnv> envs)
      : options_(options), method_(method), envs_(std::move(envs)) {}

  RunOptions options_;
  MethodSpec method_;
  std::vector<env::SwarmEnv> envs_;
  std::vector<int> copy_actions_;  // one copy's N actions (kept storage)
  int first_episode_ = -1;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_ROLLOUT_ENVS_H_
