// The spatiotemporal task chain (paper Section VI): phases that switch between episodes, each with
// its own number of users M, user process and channel environment.
#ifndef SCFL_CORE_ENV_TASK_CHAIN_H_
#define SCFL_CORE_ENV_TASK_CHAIN_H_

#include <vector>

#include "absl/status/status.h"
#include "core/env/swarm_env.h"

namespace scfl::env {

struct TaskChain {
  std::vector<PhaseSpec> phases;

  int total_episodes() const;
  // The phase index of chain episode `episode` (0-based over the whole chain). REQUIRES
  // 0 <= episode < total_episodes().
  int PhaseOf(int episode) const;
  // The episode's index inside its phase.
  int EpisodeInPhase(int episode) const;
};

// One phase of each kind with the SPEC defaults: urban = Thomas cluster with the `urban` channel,
// suburban = GMM + uniform with `suburban`, rural = homogeneous Poisson with `suburban` (SPEC 2, 5).
PhaseSpec UrbanPhase(int num_users, int episodes);
PhaseSpec SuburbanPhase(int num_users, int episodes);
PhaseSpec RuralPhase(int num_users, int episodes);

// Urban -> Suburban -> Rural, `num_users` users and `episodes` episodes in every phase.
TaskChain DefaultTaskChain(int num_users = 100, int episodes = 100);

// Each phase valid, at least one phase, names unique.
absl::Status Validate(const TaskChain& chain);

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_TASK_CHAIN_H_
