#include "core/experiment/run_options.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace scfl::experiment {
namespace {

nn::Vector WeightsOf(const env::SwarmConfig& config) { return config.reward.weights.cast<nn::Scalar>(); }

}  // namespace

absl::Status Validate(const RunOptions& o) {
  if (absl::Status s = env::Validate(o.env); !s.ok()) return s;
  if (absl::Status s = env::Validate(o.chain); !s.ok()) return s;
  if (o.interval <= 0) return absl::InvalidArgumentError("training.interval: must be > 0");
  if (o.quorum < 0 || o.quorum > o.env.num_uavs) {
    return absl::InvalidArgumentError(absl::StrCat(
        "federation.quorum: must be in [1, env.num_uavs] = [1, ", o.env.num_uavs, "] (got ",
        o.quorum, ")"));
  }
  if (o.epochs <= 0) return absl::InvalidArgumentError("training.epochs: must be > 0");
  if (o.minibatch <= 0) return absl::InvalidArgumentError("training.minibatch: must be > 0");
  if (o.critic_epochs < 0) {
    return absl::InvalidArgumentError("training.critic_epochs: must be >= 0");
  }
  if (o.critic_minibatch <= 0) {
    return absl::InvalidArgumentError("training.critic_minibatch: must be > 0");
  }
  if (!(o.actor_lr > 0) || !std::isfinite(o.actor_lr)) {
    return absl::InvalidArgumentError("training.actor_lr: must be finite and > 0");
  }
  if (!(o.critic_lr > 0) || !std::isfinite(o.critic_lr)) {
    return absl::InvalidArgumentError("training.critic_lr: must be finite and > 0");
  }
  if (!(o.gamma >= 0 && o.gamma <= 1)) {
    return absl::InvalidArgumentError("training.gamma: must be in [0, 1]");
  }
  if (!(o.gae_lambda >= 0 && o.gae_lambda <= 1)) {
    return absl::InvalidArgumentError("training.gae_lambda: must be in [0, 1]");
  }
  if (!(o.cosine_delta > 0 && o.cosine_delta <= 1)) {
    return absl::InvalidArgumentError("training.cosine_delta: must be in (0, 1]");
  }
  if (o.gdpo_memory != GdpoMemory::kRunning && o.gdpo_memory != GdpoMemory::kPerTask &&
      o.gdpo_memory != GdpoMemory::kEma) {
    return absl::InvalidArgumentError("training.gdpo_memory: unknown value");
  }
  if (!(o.gdpo_ema_decay > 0 && o.gdpo_ema_decay <= 1)) {
    return absl::InvalidArgumentError("training.gdpo_ema_decay: must be in (0, 1]");
  }
  if (o.schedule_horizon != rl::ScheduleHorizon::kRun &&
      o.schedule_horizon != rl::ScheduleHorizon::kTask) {
    return absl::InvalidArgumentError("training.schedule_horizon: unknown value");
  }
  if (!(o.clip_floor >= 0 && o.clip_floor <= rl::kInitialClipEpsilon)) {
    return absl::InvalidArgumentError("training.clip_floor: must be in [0, 0.2]");
  }
  if (!(o.entropy_floor >= 0) || !std::isfinite(o.entropy_floor)) {
    return absl::InvalidArgumentError("training.entropy_floor: must be finite and >= 0");
  }
  if (!(o.obs_clip > 0) || !std::isfinite(o.obs_clip)) {
    return absl::InvalidArgumentError("training.obs_clip: must be finite and > 0");
  }
  if (!(o.actor_max_grad_norm >= 0) || !std::isfinite(o.actor_max_grad_norm)) {
    return absl::InvalidArgumentError("training.actor_max_grad_norm: must be finite and >= 0");
  }
  if (!(o.critic_max_grad_norm >= 0) || !std::isfinite(o.critic_max_grad_norm)) {
    return absl::InvalidArgumentError("training.critic_max_grad_norm: must be finite and >= 0");
  }
  if (o.rollout_envs < 1 || o.rollout_envs > kMaxRolloutEnvs) {
    return absl::InvalidArgumentError(absl::StrCat("training.rollout_envs: must be in [1, ",
                                                   kMaxRolloutEnvs, "] (got ", o.rollout_envs,
                                                   ")"));
  }
  if (o.rollout_envs > 1) {
    for (size_t p = 0; p < o.chain.phases.size(); ++p) {
      if (o.chain.phases[p].episodes % o.rollout_envs != 0) {
        return absl::InvalidArgumentError(absl::StrCat(
            "chain.", p, ".episodes: ", o.chain.phases[p].episodes,
            " is not a multiple of training.rollout_envs = ", o.rollout_envs,
            " (the copies run a phase's episodes E at a time)"));
      }
    }
  }
  return absl::OkStatus();
}

int QuorumOf(const RunOptions& o) { return o.quorum > 0 ? o.quorum : o.env.num_uavs; }

UavLearnerOptions LearnerOptionsOf(const RunOptions& o) {
  UavLearnerOptions lo;
  lo.obs_dim = env::ObservationSize(o.env);
  lo.num_actions = env::kNumActions;
  lo.num_objectives = env::kNumObjectives;
  lo.actor_hidden = o.actor_hidden;
  return lo;
}

GbsServerOptions ServerOptionsOf(const RunOptions& o) {
  GbsServerOptions so;
  so.num_agents = o.env.num_uavs;
  so.obs_dim = env::ObservationSize(o.env);
  so.state_dim = env::StateSize(o.env);
  so.num_actions = env::kNumActions;
  so.num_objectives = env::kNumObjectives;
  so.actor_hidden = o.actor_hidden;
  so.critic_hidden = o.critic_hidden;
  so.critic_epochs = o.critic_epochs;
  so.critic_minibatch = o.critic_minibatch;
  so.actor_lr = o.actor_lr;
  so.critic_lr = o.critic_lr;
  so.gamma = o.gamma;
  so.gae_lambda = o.gae_lambda;
  so.cosine_delta = o.cosine_delta;
  so.soft_beta = o.soft_beta;
  so.gdpo_memory = o.gdpo_memory;
  so.gdpo_ema_decay = o.gdpo_ema_decay;
  so.normalize_observations = o.normalize_observations;
  so.obs_clip = o.obs_clip;
  so.normalize_values = o.normalize_values;
  so.actor_max_grad_norm = o.actor_max_grad_norm;
  so.critic_max_grad_norm = o.critic_max_grad_norm;
  so.rollout_envs = o.rollout_envs;
  so.seed = o.seed;
  so.max_tasks = static_cast<int>(o.chain.phases.size());
  return so;
}

baselines::FedMaddpgOptions MaddpgOptionsOf(const RunOptions& o) {
  baselines::FedMaddpgOptions mo = o.maddpg;
  mo.num_agents = o.env.num_uavs;
  mo.obs_dim = env::ObservationSize(o.env);
  mo.state_dim = env::StateSize(o.env);
  mo.num_actions = env::kNumActions;
  return mo;
}

rl::RoundSchedule ScheduleAt(const RunOptions& o, int episode, int64_t steps_done) {
  const rl::ScheduleOptions so{
      .horizon = o.schedule_horizon, .clip_floor = o.clip_floor, .entropy_floor = o.entropy_floor};
  const int64_t horizon = o.env.horizon;
  switch (o.schedule_horizon) {
    case rl::ScheduleHorizon::kRun: {
      const int64_t total_steps = static_cast<int64_t>(o.chain.total_episodes()) * horizon;
      return rl::Anneal(so, static_cast<double>(steps_done) / total_steps, episode);
    }
    case rl::ScheduleHorizon::kTask: {
      const int in_phase = o.chain.EpisodeInPhase(episode);
      const int64_t phase_steps =
          static_cast<int64_t>(o.chain.phases[o.chain.PhaseOf(episode)].episodes) * horizon;
      const int64_t done_in_phase =
          std::max<int64_t>(0, steps_done - static_cast<int64_t>(episode - in_phase) * horizon);
      return rl::Anneal(so, static_cast<double>(done_in_phase) / phase_steps, in_phase);
    }
  }
  return rl::Anneal(so, 0, episode);
}

UpdateOptions UpdateOptionsOf(const RunOptions& o, const rl::RoundSchedule& schedule) {
  UpdateOptions uo;
  uo.clip_epsilon = schedule.clip_epsilon;
  uo.entropy_coef = schedule.entropy_coef;
  uo.weights = WeightsOf(o.env);
  uo.normalize_advantages = o.normalize_advantages;
  return uo;
}

}  // namespace scfl::experiment
