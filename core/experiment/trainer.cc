#include "core/experiment/trainer.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/baselines/placement.h"
#include "core/experiment/evaluation.h"
#include "core/rl/rollout_buffer.h"
#include "core/rl/schedules.h"

namespace scfl::experiment {
namespace {

absl::Status Context(const absl::Status& s, const std::string& what) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat("Trainer: ", what, ": ", s.message()));
}

nn::Vector WeightsOf(const env::SwarmConfig& config) {
  return nn::Vector(config.reward.weights);
}

}  // namespace

absl::Status Validate(const TrainerOptions& o) {
  if (absl::Status s = env::Validate(o.env); !s.ok()) return s;
  if (absl::Status s = env::Validate(o.chain); !s.ok()) return s;
  if (o.interval <= 0) return absl::InvalidArgumentError("TrainerOptions.interval: must be > 0");
  if (o.epochs <= 0) return absl::InvalidArgumentError("TrainerOptions.epochs: must be > 0");
  if (o.minibatch <= 0) return absl::InvalidArgumentError("TrainerOptions.minibatch: must be > 0");
  if (o.critic_epochs < 0) {
    return absl::InvalidArgumentError("TrainerOptions.critic_epochs: must be >= 0");
  }
  if (o.critic_minibatch <= 0) {
    return absl::InvalidArgumentError("TrainerOptions.critic_minibatch: must be > 0");
  }
  if (!(o.actor_lr > 0) || !std::isfinite(o.actor_lr)) {
    return absl::InvalidArgumentError("TrainerOptions.actor_lr: must be finite and > 0");
  }
  if (!(o.critic_lr > 0) || !std::isfinite(o.critic_lr)) {
    return absl::InvalidArgumentError("TrainerOptions.critic_lr: must be finite and > 0");
  }
  if (!(o.gamma >= 0 && o.gamma <= 1)) {
    return absl::InvalidArgumentError("TrainerOptions.gamma: must be in [0, 1]");
  }
  if (!(o.gae_lambda >= 0 && o.gae_lambda <= 1)) {
    return absl::InvalidArgumentError("TrainerOptions.gae_lambda: must be in [0, 1]");
  }
  if (!(o.cosine_delta > 0 && o.cosine_delta <= 1)) {
    return absl::InvalidArgumentError("TrainerOptions.cosine_delta: must be in (0, 1]");
  }
  if (o.gdpo_memory != GdpoMemory::kRunning && o.gdpo_memory != GdpoMemory::kPerTask &&
      o.gdpo_memory != GdpoMemory::kEma) {
    return absl::InvalidArgumentError("TrainerOptions.gdpo_memory: unknown value");
  }
  if (!(o.gdpo_ema_decay > 0 && o.gdpo_ema_decay <= 1)) {
    return absl::InvalidArgumentError("TrainerOptions.gdpo_ema_decay: must be in (0, 1]");
  }
  if (o.schedule_horizon != rl::ScheduleHorizon::kRun &&
      o.schedule_horizon != rl::ScheduleHorizon::kTask) {
    return absl::InvalidArgumentError("TrainerOptions.schedule_horizon: unknown value");
  }
  if (!(o.clip_floor >= 0 && o.clip_floor <= rl::kInitialClipEpsilon)) {
    return absl::InvalidArgumentError("TrainerOptions.clip_floor: must be in [0, 0.2]");
  }
  if (!(o.entropy_floor >= 0) || !std::isfinite(o.entropy_floor)) {
    return absl::InvalidArgumentError("TrainerOptions.entropy_floor: must be finite and >= 0");
  }
  return absl::OkStatus();
}

UavLearnerOptions LearnerOptionsOf(const TrainerOptions& o) {
  UavLearnerOptions lo;
  lo.obs_dim = env::ObservationSize(o.env);
  lo.num_actions = env::kNumActions;
  lo.num_objectives = env::kNumObjectives;
  lo.actor_hidden = o.actor_hidden;
  return lo;
}

GbsServerOptions ServerOptionsOf(const TrainerOptions& o) {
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
  so.seed = o.seed;
  return so;
}

baselines::FedMaddpgOptions MaddpgOptionsOf(const TrainerOptions& o) {
  baselines::FedMaddpgOptions mo = o.maddpg;
  mo.num_agents = o.env.num_uavs;
  mo.obs_dim = env::ObservationSize(o.env);
  mo.state_dim = env::StateSize(o.env);
  mo.num_actions = env::kNumActions;
  return mo;
}

rl::RoundSchedule ScheduleAt(const TrainerOptions& o, int episode, int64_t steps_done) {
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

UpdateOptions UpdateOptionsOf(const TrainerOptions& o, const rl::RoundSchedule& schedule) {
  UpdateOptions uo;
  uo.clip_epsilon = schedule.clip_epsilon;
  uo.entropy_coef = schedule.entropy_coef;
  uo.weights = WeightsOf(o.env);
  uo.normalize_advantages = o.normalize_advantages;
  return uo;
}

Trainer::Trainer(const TrainerOptions& options, const MethodSpec& method, env::SwarmEnv env)
    : options_(options),
      method_(method),
      env_(std::move(env)),
      maddpg_stats_(env::kNumObjectives),
      maddpg_rng_(Rng::Stream(options.seed, "maddpg")),
      kmeans_rng_(Rng::Stream(options.seed, "kmeans")) {}

absl::StatusOr<Trainer> Trainer::Create(const TrainerOptions& options, const MethodSpec& method) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  absl::StatusOr<env::SwarmEnv> env = env::SwarmEnv::Create(options.env);
  if (!env.ok()) return env.status();
  Trainer t(options, method, std::move(*env));
  const int n = options.env.num_uavs;
  switch (method.learner) {
    case LearnerKind::kMappo: {
      absl::StatusOr<GbsServer> server = GbsServer::Create(ServerOptionsOf(options), method);
      if (!server.ok()) return server.status();
      t.server_.emplace(std::move(*server));
      const UavLearnerOptions lo = LearnerOptionsOf(options);
      for (int i = 0; i < n; ++i) {
        absl::StatusOr<UavLearner> l = UavLearner::Create(i, lo, method, t.server_->actor_params());
        if (!l.ok()) return l.status();
        t.learners_.push_back(std::move(*l));
        t.act_rngs_.push_back(Rng::Stream(options.seed, "agent").Child(i));
        t.stage1_rngs_.push_back(Rng::Stream(options.seed, "stage1").Child(i));
        t.minibatch_rngs_.push_back(Rng::Stream(options.seed, "minibatch").Child(i));
      }
      break;
    }
    case LearnerKind::kMaddpg: {
      Rng init = Rng::Stream(options.seed, "maddpg_init");
      absl::StatusOr<baselines::FedMaddpg> m =
          baselines::FedMaddpg::Create(MaddpgOptionsOf(options), init);
      if (!m.ok()) return m.status();
      t.maddpg_.emplace(std::move(*m));
      break;
    }
    case LearnerKind::kStaticKmeans:
      break;
  }
  return t;
}

absl::StatusOr<std::vector<EpisodeRow>> Trainer::Run() {
  std::vector<EpisodeRow> rows;
  const int total = options_.chain.total_episodes();
  for (int e = 0; e < total; ++e) {
    const env::PhaseSpec& phase = options_.chain.phases[options_.chain.PhaseOf(e)];
    if (absl::Status s = StartEpisode(options_, method_, env::EpisodeSeed(options_.seed, e), phase, env_);
        !s.ok()) {
      return Context(s, "env reset");
    }
    EpisodeRow row;
    row.method = method_.name;
    row.seed = options_.seed;
    row.phase = phase.name;
    row.episode = e;
    row.episode_in_phase = options_.chain.EpisodeInPhase(e);
    row.num_users = phase.users.num_users;
    absl::Status s;
    switch (method_.learner) {
      case LearnerKind::kMappo: s = RunMappoEpisode(e, &row); break;
      case LearnerKind::kMaddpg: s = RunMaddpgEpisode(e, &row); break;
      case LearnerKind::kStaticKmeans: s = RunKmeansEpisode(e, &row); break;
    }
    if (!s.ok()) return s;
    FinishEpisode(env_.t(), &row);
    rows.push_back(std::move(row));
  }
  return rows;
}

absl::Status Trainer::RunMappoEpisode(int episode, EpisodeRow* row) {
  const int n = options_.env.num_uavs;
  const int horizon = options_.env.horizon;
  const bool last_of_phase =
      options_.chain.EpisodeInPhase(episode) ==
      options_.chain.phases[options_.chain.PhaseOf(episode)].episodes - 1;
  std::vector<nn::Vector> states = {env_.last().state};
  std::vector<int> actions(n);
  std::vector<Action> acts(n);
  for (int t = 0; t < horizon; ++t) {
    const nn::Matrix obs = env_.last().observations;
    for (int i = 0; i < n; ++i) {
      absl::StatusOr<Action> a = learners_[i].Act(obs.col(i), false, act_rngs_[i]);
      if (!a.ok()) return Context(a.status(), "act");
      acts[i] = *a;
      actions[i] = a->action;
    }
    absl::StatusOr<const env::StepResult*> step = env_.Step(actions);
    if (!step.ok()) return Context(step.status(), "env step");
    const env::StepResult& r = **step;
    AddStep(r, row);
    for (int i = 0; i < n; ++i) {
      if (absl::Status s = learners_[i].Store(obs.col(i), acts[i].action, acts[i].log_prob,
                                              r.rewards.col(i), r.done);
          !s.ok()) {
        return Context(s, "store");
      }
    }
    states.push_back(r.state);
    ++steps_done_;
    const bool episode_end = r.done || t + 1 == horizon;
    if (learners_[0].num_steps() == options_.interval || episode_end) {
      nn::Matrix s(env_.state_dim(), static_cast<Eigen::Index>(states.size()));
      for (size_t c = 0; c < states.size(); ++c) s.col(c) = states[c];
      if (absl::Status st = Federate(s, episode, episode_end && last_of_phase, row); !st.ok()) {
        return st;
      }
      states = {r.state};
    }
    if (r.done) break;
  }
  return absl::OkStatus();
}

absl::Status Trainer::Federate(const nn::Matrix& states, int episode, bool end_task,
                               EpisodeRow* row) {
  GbsServer& server = *server_;
  std::vector<align::RewardStats> local;
  for (const UavLearner& l : learners_) local.push_back(l.LocalRewardStats());
  absl::StatusOr<align::RewardStats> global = server.MergeStats(local);
  if (!global.ok()) return Context(global.status(), "merge stats");
  std::vector<nn::Matrix> rewards;
  for (const UavLearner& l : learners_) {
    absl::StatusOr<nn::Matrix> z = l.NormalisedRewards(*global);  // eq. 17
    if (!z.ok()) return Context(z.status(), "normalise rewards");
    rewards.push_back(std::move(*z));
  }
  // Episode ends are time limits: bootstrap from the final state (done = false).
  absl::StatusOr<AdvantageSummary> adv = server.ComputeAdvantages(states, rewards, false);
  if (!adv.ok()) return Context(adv.status(), "advantages");

  const UpdateOptions uo = UpdateOptionsOf(options_, ScheduleAt(options_, episode, steps_done_));
  const int n = static_cast<int>(learners_.size());
  const int t_count = learners_[0].num_steps();
  for (int epoch = 0; epoch < options_.epochs; ++epoch) {
    std::vector<std::vector<std::vector<int>>> mbs(n);
    for (int i = 0; i < n; ++i) {
      mbs[i] = rl::MinibatchIndices(t_count, options_.minibatch, minibatch_rngs_[i]);
    }
    for (size_t b = 0; b < mbs[0].size(); ++b) {
      std::vector<align::ClientUpdate> uploads;
      std::vector<LocalDiagnostics> diags;
      for (int i = 0; i < n; ++i) {
        absl::StatusOr<LearnerUpdate> u =
            learners_[i].ComputeUpdate(adv->advantages[i], mbs[i][b], uo, stage1_rngs_[i]);
        if (!u.ok()) return Context(u.status(), "learner update");
        uploads.push_back(std::move(u->upload));
        diags.push_back(std::move(u->diagnostics));
      }
      absl::StatusOr<RoundResult> round = server.ApplyRound(uploads, diags);
      if (!round.ok()) return Context(round.status(), "round");
      for (UavLearner& l : learners_) {
        if (absl::Status s = l.SetActor(round->actor_params); !s.ok()) return Context(s, "broadcast");
      }
      ++row->rounds;
      if (round_observer_) round_observer_(episode, round->summary);
    }
  }
  if (end_task) {
    std::vector<align::DiagonalFisher> fishers;
    if (method_.ewc) {
      for (const UavLearner& l : learners_) {
        absl::StatusOr<align::DiagonalFisher> f = l.FisherContribution();
        if (!f.ok()) return Context(f.status(), "fisher");
        fishers.push_back(std::move(*f));
      }
    }
    absl::StatusOr<TaskEndSummary> end = server.EndTask(row->phase, fishers);
    if (!end.ok()) return Context(end.status(), "end task");
  }
  for (UavLearner& l : learners_) l.ClearInterval();
  return absl::OkStatus();
}

absl::Status Trainer::RunMaddpgEpisode(int episode, EpisodeRow* row) {
  baselines::FedMaddpg& m = *maddpg_;
  const nn::Vector w = WeightsOf(options_.env);
  for (int t = 0; t < options_.env.horizon; ++t) {
    baselines::MaddpgTransition tr;
    tr.state = env_.last().state;
    tr.obs = env_.last().observations;
    tr.actions = m.ActAll(tr.obs, true, maddpg_rng_);
    absl::StatusOr<const env::StepResult*> step = env_.Step(tr.actions);
    if (!step.ok()) return Context(step.status(), "env step");
    const env::StepResult& r = **step;
    AddStep(r, row);
    // The scalarised normalised team reward: z-score with the running statistics (eq. 17), then
    // the mean over UAVs of w . z_i.
    const nn::Matrix raw = r.rewards.transpose();  // N x K
    if (absl::Status s = maddpg_stats_.Update(raw); !s.ok()) return Context(s, "reward stats");
    absl::StatusOr<nn::Matrix> z = maddpg_stats_.Normalize(raw);
    if (!z.ok()) return Context(z.status(), "normalise rewards");
    tr.reward = (*z * w).mean();
    tr.next_state = r.state;
    tr.next_obs = r.observations;
    tr.done = false;  // time limit
    if (absl::Status s = m.Store(tr); !s.ok()) return Context(s, "replay");
    absl::StatusOr<baselines::MaddpgDiagnostics> d = m.Update(maddpg_rng_);
    if (!d.ok()) return Context(d.status(), "maddpg update");
    if (d->updated) ++row->rounds;
    ++steps_done_;
    if (r.done) break;
  }
  return absl::OkStatus();
}

absl::Status Trainer::RunKmeansEpisode(int episode, EpisodeRow* row) {
  absl::StatusOr<baselines::KmeansPlan> plan = baselines::PlanKmeans(
      options_.env, nn::Matrix(env_.uav_positions()), nn::Matrix(env_.users().positions()),
      options_.kmeans_altitude_m, method_.place_at_reset, kmeans_rng_);
  if (!plan.ok()) return Context(plan.status(), "k-means placement");
  const baselines::MoveSteps steps = baselines::StepsOf(options_.env);
  for (int t = 0; t < options_.env.horizon; ++t) {
    const std::vector<int> actions =
        baselines::StaticKMeansActions(nn::Matrix(env_.uav_positions()), plan->targets,
                                       plan->target_of_uav, steps);
    absl::StatusOr<const env::StepResult*> step = env_.Step(actions);
    if (!step.ok()) return Context(step.status(), "env step");
    AddStep(**step, row);
    ++steps_done_;
    if ((*step)->done) break;
  }
  return absl::OkStatus();
}

}  // namespace scfl::experiment
