#include "services/learner/learner_service.h"

#include <cmath>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/env/swarm_env.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/networks.h"
#include "core/rl/rollout_buffer.h"
#include "services/common/convert.h"
#include "core/experiment/trainer.h"

namespace scfl::services {
namespace {

absl::Status Prefixed(const absl::Status& s, const std::string& prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, s.message()));
}

absl::Status RequireLearners(const experiment::MethodSpec& method) {
  if (method.learner == experiment::LearnerKind::kMappo) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrFormat(
      "method %s is a central-planner baseline hosted by the federation service; it has no "
      "learner",
      method.name));
}

}  // namespace

absl::StatusOr<nn::Vector> InitialGlobalActor(const experiment::RunConfig& config) {
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config.method);
  if (!method.ok()) return Prefixed(method.status(), "run.method: ");
  if (absl::Status s = RequireLearners(*method); !s.ok()) return s;
  absl::StatusOr<experiment::GbsServer> server =
      experiment::GbsServer::Create(ServerOptionsOf(config.trainer), *method);
  if (!server.ok()) return server.status();
  return server->actor_params();
}

LearnerService::LearnerService(Metrics* metrics) : metrics_(metrics) {}

absl::StatusOr<LearnerService::Agent*> LearnerService::Configured() {
  if (!agent_.has_value()) {
    return absl::FailedPreconditionError("LearnerService: not configured (call Configure first)");
  }
  return &*agent_;
}

absl::Status LearnerService::Configure(const pb::ConfigureLearnerRequest& request,
                                       pb::ConfigureLearnerResponse* response) {
  absl::StatusOr<experiment::RunConfig> config =
      experiment::ParseRunConfig(request.config().yaml());
  if (!config.ok()) return Prefixed(config.status(), "config: ");
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config->method);
  if (!method.ok()) return Prefixed(method.status(), "config: run.method: ");
  if (absl::Status s = RequireLearners(*method); !s.ok()) return s;
  const int n = config->trainer.env.num_uavs;
  if (request.uav_id() < 0 || request.uav_id() >= n) {
    return absl::InvalidArgumentError(
        absl::StrFormat("uav_id: %d outside [0, %d)", request.uav_id(), n));
  }
  const experiment::UavLearnerOptions lo = LearnerOptionsOf(config->trainer);
  Rng unused(0);
  const nn::Mlp shape(experiment::ActorSpec(lo.obs_dim, lo.num_actions, lo.actor_hidden), unused);
  absl::StatusOr<nn::Vector> params =
      FromProto(request.actor_params(), "actor_params", static_cast<int>(shape.num_params()));
  if (!params.ok()) return params.status();
  absl::StatusOr<experiment::UavLearner> learner =
      experiment::UavLearner::Create(request.uav_id(), lo, *method, *params);
  if (!learner.ok()) return learner.status();

  const uint64_t seed = config->trainer.seed;
  const uint64_t id = static_cast<uint64_t>(request.uav_id());
  Agent agent{.config = *config,
              .learner = std::move(*learner),
              .act_rng = Rng::Stream(seed, "agent").Child(id),
              .stage1_rng = Rng::Stream(seed, "stage1").Child(id),
              .minibatch_rng = Rng::Stream(seed, "minibatch").Child(id),
              .pending = std::nullopt,
              .round = std::nullopt};
  response->set_obs_dim(lo.obs_dim);
  response->set_num_params(shape.num_params());
  absl::MutexLock lock(&mu_);
  agent_.emplace(std::move(agent));
  return absl::OkStatus();
}

absl::Status LearnerService::Act(const pb::ActRequest& request, pb::ActResponse* response) {
  response->Clear();  // a stream's caller may reuse its response
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  Agent& a = **agent;
  const experiment::UavLearnerOptions& lo = a.learner.options();

  // Validate the whole request before applying any of it.
  const bool has_feedback = request.feedback().raw_reward_size() > 0;
  const bool has_obs = request.observation_size() > 0;
  if (!has_feedback && !has_obs) {
    if (request.feedback().done()) {
      return absl::InvalidArgumentError("feedback.raw_reward: empty, but feedback.done is set");
    }
    return absl::InvalidArgumentError(
        "observation: empty, and no feedback.raw_reward either (nothing to do)");
  }
  nn::Vector reward;
  if (has_feedback) {
    absl::StatusOr<nn::Vector> r =
        FromProto(request.feedback().raw_reward(), "feedback.raw_reward", lo.num_objectives);
    if (!r.ok()) return r.status();
    reward = std::move(*r);
    if (!a.pending.has_value()) {
      return absl::FailedPreconditionError("feedback: no action is pending (act first)");
    }
    if (a.round.has_value()) {
      return absl::FailedPreconditionError(
          "feedback: the interval's advantages are set; call EndInterval before storing steps");
    }
  }
  nn::Vector obs;
  if (has_obs) {
    absl::StatusOr<nn::Vector> o = FromProto(request.observation(), "observation", lo.obs_dim);
    if (!o.ok()) return o.status();
    obs = std::move(*o);
    if (a.pending.has_value() && !has_feedback) {
      return absl::FailedPreconditionError(
          "observation: the previous action is still pending; send its feedback first");
    }
  }

  // Act on a copy of the stream, then store and commit.
  Rng rng = a.act_rng;
  experiment::Action action;
  if (has_obs) {
    absl::StatusOr<experiment::Action> act = a.learner.Act(obs, request.greedy(), rng);
    if (!act.ok()) return act.status();
    action = *act;
  }
  if (has_feedback) {
    if (absl::Status s = a.learner.Store(a.pending->obs, a.pending->action.action,
                                         a.pending->action.log_prob, reward,
                                         request.feedback().done());
        !s.ok()) {
      return s;
    }
    a.pending.reset();
  }
  if (has_obs) {
    a.act_rng = rng;
    a.pending = Pending{std::move(obs), action};
    ++a.actions;
    response->set_acted(true);
    response->set_action(action.action);
    response->set_log_prob(action.log_prob);
  }
  response->set_num_steps(a.learner.num_steps());
  return absl::OkStatus();
}

absl::Status LearnerService::GetRewardStats(const pb::GetRewardStatsRequest& request,
                                            pb::GetRewardStatsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  const experiment::UavLearner& l = (*agent)->learner;
  response->set_uav_id(l.id());
  ToProto(l.LocalRewardStats(), response->mutable_stats());
  response->set_num_steps(l.num_steps());
  return absl::OkStatus();
}

absl::Status LearnerService::NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                              pb::NormaliseRewardsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  const experiment::UavLearner& l = (*agent)->learner;
  absl::StatusOr<align::RewardStats> global =
      FromProto(request.global(), "global", l.options().num_objectives);
  if (!global.ok()) return global.status();
  if (global->count() == 0) {
    return absl::InvalidArgumentError("global: empty statistics (count 0)");
  }
  if (l.num_steps() == 0) {
    return absl::FailedPreconditionError("NormaliseRewards: no step stored in the interval");
  }
  absl::StatusOr<nn::Matrix> z = l.NormalisedRewards(*global);  // eq. 17
  if (!z.ok()) return z.status();
  response->set_uav_id(l.id());
  ToProto(*z, response->mutable_rewards());
  return absl::OkStatus();
}

absl::Status LearnerService::SetAdvantages(const pb::SetAdvantagesRequest& request,
                                           pb::SetAdvantagesResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  Agent& a = **agent;
  const int t_count = a.learner.num_steps();
  if (t_count == 0) {
    return absl::FailedPreconditionError("SetAdvantages: no step stored in the interval");
  }
  absl::StatusOr<nn::Matrix> adv =
      FromProto(request.advantages(), "advantages", t_count, a.learner.options().num_objectives);
  if (!adv.ok()) return adv.status();
  if (!(request.clip_epsilon() >= 0.0 && request.clip_epsilon() < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("clip_epsilon: %g outside [0, 1)", request.clip_epsilon()));
  }
  if (!std::isfinite(request.entropy_coef())) {
    return absl::InvalidArgumentError("entropy_coef: not finite");
  }
  if (request.minibatch() <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("minibatch: %d, must be > 0", request.minibatch()));
  }
  Round round;
  round.advantages = std::move(*adv);
  // The Trainer's options (experiment::UpdateOptionsOf): the config's weights and
  // training.normalize_advantages, with the schedule the driver sent.
  round.options = experiment::UpdateOptionsOf(
      a.config.trainer, rl::RoundSchedule{.clip_epsilon = request.clip_epsilon(),
                                          .entropy_coef = request.entropy_coef()});
  round.minibatch = request.minibatch();
  round.num_batches = (t_count + round.minibatch - 1) / round.minibatch;
  response->set_num_batches(round.num_batches);
  a.round = std::move(round);
  return absl::OkStatus();
}

absl::Status LearnerService::ComputeUpdate(const pb::ComputeUpdateRequest& request,
                                           pb::ComputeUpdateResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  Agent& a = **agent;
  if (!a.round.has_value()) {
    return absl::FailedPreconditionError("ComputeUpdate: no advantages (call SetAdvantages first)");
  }
  Round& round = *a.round;
  const int epoch = request.epoch();
  const int batch = request.batch();
  const bool new_epoch = epoch == round.epoch + 1;
  if (new_epoch) {
    if (batch != 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("batch: %d; epoch %d starts at batch 0", batch, epoch));
    }
  } else if (round.epoch >= 0 && epoch == round.epoch) {  // the current epoch (one has started)
    if (batch < 0 || batch >= round.num_batches) {
      return absl::InvalidArgumentError(
          absl::StrFormat("batch: %d outside [0, %d)", batch, round.num_batches));
    }
  } else {
    return absl::InvalidArgumentError(absl::StrFormat(
        "epoch: %d; expected %d (a new epoch, from batch 0)%s", epoch, round.epoch + 1,
        round.epoch >= 0 ? absl::StrFormat(" or %d (the current one)", round.epoch) : ""));
  }
  // Draw on copies of the streams; commit them with the result.
  Rng minibatch_rng = a.minibatch_rng;
  std::vector<std::vector<int>> batches;
  if (new_epoch) {
    batches = rl::MinibatchIndices(a.learner.num_steps(), round.minibatch, minibatch_rng);
  }
  const std::vector<std::vector<int>>& used = new_epoch ? batches : round.batches;
  Rng stage1_rng = a.stage1_rng;
  absl::StatusOr<experiment::LearnerUpdate> update =
      a.learner.ComputeUpdate(round.advantages, used[batch], round.options, stage1_rng);
  if (!update.ok()) return update.status();

  if (new_epoch) {
    a.minibatch_rng = minibatch_rng;
    round.batches = std::move(batches);
    round.epoch = epoch;
  }
  a.stage1_rng = stage1_rng;
  ++a.updates;
  response->set_uav_id(a.learner.id());
  ToProto(update->upload.g, response->mutable_gradient());
  response->set_num_samples(update->upload.num_samples);
  ToProto(update->diagnostics, response->mutable_diagnostics());
  return absl::OkStatus();
}

absl::Status LearnerService::SetActor(const pb::SetActorRequest& request,
                                      pb::SetActorResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  experiment::UavLearner& l = (*agent)->learner;
  absl::StatusOr<nn::Vector> params =
      FromProto(request.actor_params(), "actor_params", static_cast<int>(l.actor().num_params()));
  if (!params.ok()) return params.status();
  return l.SetActor(*params);
}

absl::Status LearnerService::GetFisher(const pb::GetFisherRequest& request,
                                       pb::GetFisherResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  const experiment::UavLearner& l = (*agent)->learner;
  if (l.num_steps() == 0) {
    return absl::FailedPreconditionError("GetFisher: no step stored in the interval");
  }
  absl::StatusOr<align::DiagonalFisher> f = l.FisherContribution();
  if (!f.ok()) return f.status();
  response->set_uav_id(l.id());
  ToProto(f->sum_sq(), response->mutable_sum_sq());
  response->set_count(f->count());
  return absl::OkStatus();
}

absl::Status LearnerService::EndInterval(const pb::EndIntervalRequest& request,
                                         pb::EndIntervalResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<Agent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  (*agent)->learner.ClearInterval();
  (*agent)->round.reset();
  return absl::OkStatus();
}

absl::Status LearnerService::GetStatus(const pb::GetLearnerStatusRequest& request,
                                       pb::LearnerStatus* response) {
  absl::MutexLock lock(&mu_);
  response->set_configured(agent_.has_value());
  if (!agent_.has_value()) return absl::OkStatus();
  response->set_uav_id(agent_->learner.id());
  response->set_method(agent_->learner.method().name);
  response->set_num_steps(agent_->learner.num_steps());
  response->set_actions(agent_->actions);
  response->set_updates(agent_->updates);
  return absl::OkStatus();
}

}  // namespace scfl::services
