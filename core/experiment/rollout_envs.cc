#include "core/experiment/rollout_envs.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "core/env/task_chain.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/strategy.h"

namespace scfl::experiment {

int RolloutCopies(const RunOptions& options, const MethodSpec& method) {
  return UsesAgents(method) ? options.rollout_envs : 1;
}

absl::StatusOr<RolloutEnvs> RolloutEnvs::Create(const RunOptions& options,
                                                const MethodSpec& method) {
  const int copies = RolloutCopies(options, method);
  if (copies < 1 || copies > kMaxRolloutEnvs) {
    return absl::InvalidArgumentError(absl::StrCat("training.rollout_envs: must be in [1, ",
                                                   kMaxRolloutEnvs, "] (got ", copies, ")"));
  }
  std::vector<env::SwarmEnv> envs;
  envs.reserve(copies);
  for (int c = 0; c < copies; ++c) {
    absl::StatusOr<env::SwarmEnv> e = env::SwarmEnv::Create(options.env);
    if (!e.ok()) return e.status();
    envs.push_back(*std::move(e));
  }
  return RolloutEnvs(options, method, std::move(envs));
}

absl::Status RolloutEnvs::Reset(int first_episode) {
  const env::TaskChain& chain = options_.chain;
  const int copies = this->copies();
  if (first_episode < 0 || first_episode % copies != 0 ||
      first_episode + copies > chain.total_episodes()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "episode: ", first_episode, copies > 1 ? absl::StrCat(" does not start a group of ", copies,
                                                              " episodes (training.rollout_envs) in")
                                               : std::string(" not in"),
        " [0, ", chain.total_episodes(), ")"));
  }
  // A copy's reset can only fail on its phase (checked by the config): copies already reset
  // then start episodes the next Reset restarts anyway.
  for (int c = 0; c < copies; ++c) {
    const int e = first_episode + c;
    if (absl::Status s = StartEpisode(options_, method_, env::EpisodeSeed(options_.seed, e),
                                      chain.phases[chain.PhaseOf(e)], envs_[c]);
        !s.ok()) {
      first_episode_ = -1;
      return s;
    }
  }
  first_episode_ = first_episode;
  return absl::OkStatus();
}

absl::Status RolloutEnvs::Step(const std::vector<int>& actions) {
  const int copies = this->copies();
  const int n = options_.env.num_uavs;
  if (first_episode_ < 0) return absl::FailedPreconditionError("step before reset");
  if (static_cast<int>(actions.size()) != copies * n) {
    return absl::InvalidArgumentError(
        copies == 1 ? absl::StrCat("actions: expected ", n, " actions, got ", actions.size())
                    : absl::StrCat("actions: expected ", copies * n, " actions (", n, " UAVs x ",
                                   copies, " env copies), got ", actions.size()));
  }
  if (copies == 1) {
    absl::StatusOr<const env::StepResult*> r = envs_[0].Step(actions);
    return r.status();
  }
  for (size_t j = 0; j < actions.size(); ++j) {
    if (actions[j] < 0 || actions[j] >= env::kNumActions) {
      return absl::InvalidArgumentError(absl::StrCat("actions[", j, "] (copy ", j / n, ", UAV ",
                                                     j % n, "): ", actions[j],
                                                     " is not an action in [0, ",
                                                     env::kNumActions, ")"));
    }
  }
  if (envs_[0].last().done) {
    return absl::FailedPreconditionError("step after the episode ended; reset first");
  }
  for (int c = 0; c < copies; ++c) {
    copy_actions_.assign(actions.begin() + c * n, actions.begin() + (c + 1) * n);
    // Cannot fail on the actions checked above, the copies being in lockstep.
    absl::StatusOr<const env::StepResult*> r = envs_[c].Step(copy_actions_);
    if (!r.ok()) return absl::InternalError(absl::StrCat("env copy ", c, ": ", r.status().message()));
  }
  return absl::OkStatus();
}

}  // namespace scfl::experiment
