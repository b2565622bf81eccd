#include "services/learner/learner_service.h"

#include <cmath>
#include <optional>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/env/swarm_env.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/networks.h"
#include "core/experiment/run_options.h"
#include "core/experiment/strategy.h"
#include "services/common/clients.h"
#include "services/common/convert.h"

namespace scfl::services {
namespace {

absl::Status Prefixed(const absl::Status& s, const std::string& prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, s.message()));
}

absl::Status RequireLearners(const experiment::MethodSpec& method) {
  if (experiment::UsesAgents(method)) return absl::OkStatus();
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
      experiment::GbsServer::Create(experiment::ServerOptionsOf(config.run), *method);
  if (!server.ok()) return server.status();
  return server->actor_params();
}

LearnerService::LearnerService(Metrics* metrics, EnvConnector connect, std::string env_address)
    : metrics_(metrics), connect_(std::move(connect)), env_address_(std::move(env_address)) {
  if (!connect_) {
    connect_ = [](const std::string& address) -> absl::StatusOr<std::unique_ptr<EnvApi>> {
      // A bogus address came back only later, as UNAVAILABLE or UNKNOWN from RunSteps (issue 24).
      if (absl::Status s = ValidateAddress(address, ""); !s.ok()) return s;
      return std::make_unique<EnvClient>(MakeChannel(address), "env at " + address);
    };
  }
}

absl::StatusOr<experiment::UavAgent*> LearnerService::Configured() {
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
  const experiment::UavLearnerOptions lo = LearnerOptionsOf(config->run);
  Rng unused(0);
  const nn::Mlp shape(experiment::ActorSpec(lo.obs_dim, lo.num_actions, lo.actor_hidden), unused);
  absl::StatusOr<nn::Vector> params =
      FromProto(request.actor_params(), "actor_params", static_cast<int>(shape.num_params()));
  if (!params.ok()) return params.status();
  absl::StatusOr<experiment::UavAgent> agent =
      experiment::UavAgent::Create(request.uav_id(), config->run, *method, *params);
  if (!agent.ok()) return agent.status();
  if (request.has_obs_stats()) {  // a learner rejoining mid-run: normalise as the others do
    if (!agent->normalizes_observations()) {
      return absl::InvalidArgumentError(
          "obs_stats: observation statistics sent, but observation normalisation is off "
          "(training.normalize_observations)");
    }
    absl::StatusOr<align::RewardStats> obs =
        FromProto(request.obs_stats(), "obs_stats", agent->obs_dim());
    if (!obs.ok()) return obs.status();
    if (absl::Status s = agent->SetObservationStats(*obs); !s.ok()) return s;
  }
  const std::string env_address =
      env_address_.empty() ? request.env_address() : env_address_;
  std::unique_ptr<EnvApi> env;
  if (!env_address.empty()) {
    absl::StatusOr<std::unique_ptr<EnvApi>> e = connect_(env_address);
    if (!e.ok()) return Prefixed(e.status(), "env_address: ");
    env = *std::move(e);
  }
  response->set_obs_dim(lo.obs_dim);
  response->set_num_params(shape.num_params());
  absl::MutexLock lock(&mu_);
  agent_.emplace(*std::move(agent));
  env_ = std::move(env);
  return absl::OkStatus();
}

absl::Status LearnerService::RunSteps(const pb::RunStepsRequest& request,
                                      pb::RunStepsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  experiment::UavAgent& a = **agent;
  if (env_ == nullptr) {
    return absl::FailedPreconditionError(
        "RunSteps: no env to step (Configure with env_address, or start the learner with "
        "--env-address)");
  }
  if (request.max_steps() < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_steps: %d, must be >= 1", request.max_steps()));
  }
  const int copies = a.copies();
  const int obs_dim = a.obs_dim();
  absl::StatusOr<nn::Vector> first =
      FromProto(request.observation(), "observation", copies * obs_dim);
  if (!first.ok()) return first.status();
  nn::Matrix obs = Eigen::Map<const nn::Matrix>(first->data(), obs_dim, copies);  // copy c: col c
  const int id = a.id();
  const int k = a.learner().options().num_objectives;
  pb::StepRequest step;
  pb::StepResponse result;
  nn::Matrix reward(k, copies);
  int t = request.t();
  int steps = 0;
  bool done = false;
  // Algorithm 1, l. 4-7 for this UAV: act on o_i(t) in every env copy (one batched forward),
  // submit the E actions to the env's barrier, store the transitions with r_i(t), go on with
  // o_i(t + 1).
  while (steps < request.max_steps() && !done) {
    absl::StatusOr<const std::vector<experiment::Action>*> act =
        a.StepCopies(nullptr, false, &obs, false);
    if (!act.ok()) return act.status();
    step.Clear();
    step.set_t(t);
    for (int c = 0; c < copies; ++c) {
      pb::UavAction* ua = step.add_actions();
      ua->set_uav_id(id);
      ua->set_action((**act)[c].action);
      ua->set_copy(c);
    }
    if (absl::Status s = env_->Step(step, &result); !s.ok()) return Prefixed(s, "env: ");
    if (absl::Status s = CheckCopies(result, copies, "Step"); !s.ok()) {
      return absl::InternalError(absl::StrCat("env: ", s.message()));
    }
    for (int c = 0; c < copies; ++c) {
      const pb::StepResponse& copy = CopyOf(result, c);
      const pb::Matrix& r = copy.rewards();
      const pb::Matrix& o = copy.observations();
      if (r.rows() != k || r.cols() <= id || r.data_size() != r.rows() * r.cols() ||
          o.rows() != obs_dim || o.cols() <= id || o.data_size() != o.rows() * o.cols()) {
        return absl::InternalError("env: Step answered rewards or observations of the wrong shape");
      }
      // The env's double values, rounded to the networks' scalars as the embedded mode does.
      reward.col(c) =
          Eigen::Map<const Eigen::VectorXd>(r.data().data() + static_cast<ptrdiff_t>(id) * k, k)
              .cast<nn::Scalar>();
      obs.col(c) = Eigen::Map<const Eigen::VectorXd>(
                       o.data().data() + static_cast<ptrdiff_t>(id) * obs_dim, obs_dim)
                       .cast<nn::Scalar>();
    }
    done = result.done();
    if (absl::StatusOr<const std::vector<experiment::Action>*> stored =
            a.StepCopies(&reward, done, nullptr, false);
        !stored.ok()) {
      return stored.status();
    }
    ++t;
    ++steps;
  }
  response->set_steps(steps);
  response->set_done(done);
  return absl::OkStatus();
}

absl::Status LearnerService::Act(const pb::ActRequest& request, pb::ActResponse* response) {
  response->Clear();  // a stream's caller may reuse its response
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  experiment::UavAgent& a = **agent;
  const experiment::UavLearnerOptions& lo = a.learner().options();
  std::optional<nn::Vector> reward, obs;
  if (request.feedback().raw_reward_size() > 0) {
    absl::StatusOr<nn::Vector> r =
        FromProto(request.feedback().raw_reward(), "feedback.raw_reward", lo.num_objectives);
    if (!r.ok()) return r.status();
    reward = *std::move(r);
  }
  if (request.observation_size() > 0) {
    absl::StatusOr<nn::Vector> o = FromProto(request.observation(), "observation", lo.obs_dim);
    if (!o.ok()) return o.status();
    obs = *std::move(o);
  }
  absl::StatusOr<std::optional<experiment::Action>> action =
      a.Step(reward ? &*reward : nullptr, request.feedback().done(), obs ? &*obs : nullptr,
             request.greedy());
  if (!action.ok()) return action.status();
  if (action->has_value()) {
    response->set_acted(true);
    response->set_action((*action)->action);
    response->set_log_prob((*action)->log_prob);
  }
  response->set_num_steps(a.num_steps());
  return absl::OkStatus();
}

absl::Status LearnerService::GetRewardStats(const pb::GetRewardStatsRequest& request,
                                            pb::GetRewardStatsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  response->set_uav_id((*agent)->id());
  ToProto((*agent)->LocalRewardStats(), response->mutable_stats());
  if ((*agent)->normalizes_observations()) {
    ToProto((*agent)->LocalObservationStats(), response->mutable_obs_stats());
  }
  response->set_num_steps((*agent)->num_steps());
  return absl::OkStatus();
}

absl::Status LearnerService::NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                              pb::NormaliseRewardsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  absl::StatusOr<align::RewardStats> global =
      FromProto(request.global(), "global", (*agent)->learner().options().num_objectives);
  if (!global.ok()) return global.status();
  // Observation normalisation: the merged statistics for the next interval, checked before
  // anything is applied.
  std::optional<align::RewardStats> global_obs;
  if ((*agent)->normalizes_observations()) {
    absl::StatusOr<align::RewardStats> o =
        FromProto(request.global_obs(), "global_obs", (*agent)->obs_dim());
    if (!o.ok()) return o.status();
    global_obs = *std::move(o);
  } else if (request.has_global_obs()) {
    return absl::InvalidArgumentError(
        "global_obs: observation statistics sent, but observation normalisation is off "
        "(training.normalize_observations)");
  }
  absl::StatusOr<nn::Matrix> z = (*agent)->NormalisedRewards(*global);  // eq. 17
  if (!z.ok()) return z.status();
  if (global_obs.has_value()) {
    if (absl::Status s = (*agent)->SetObservationStats(*global_obs); !s.ok()) return s;
  }
  response->set_uav_id((*agent)->id());
  ToProto(*z, response->mutable_rewards());
  return absl::OkStatus();
}

absl::Status LearnerService::SetAdvantages(const pb::SetAdvantagesRequest& request,
                                           pb::SetAdvantagesResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  experiment::UavAgent& a = **agent;
  if (a.num_steps() == 0) {
    return absl::FailedPreconditionError("SetAdvantages: no step stored in the interval");
  }
  absl::StatusOr<nn::Matrix> adv = FromProto(request.advantages(), "advantages", a.num_steps(),
                                             a.learner().options().num_objectives);
  if (!adv.ok()) return adv.status();
  absl::StatusOr<int> num_batches = a.SetAdvantages(
      *adv,
      rl::RoundSchedule{.clip_epsilon = request.clip_epsilon(),
                        .entropy_coef = request.entropy_coef()},
      request.minibatch());
  if (!num_batches.ok()) return num_batches.status();
  response->set_num_batches(*num_batches);
  return absl::OkStatus();
}

absl::Status LearnerService::ComputeUpdate(const pb::ComputeUpdateRequest& request,
                                           pb::ComputeUpdateResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  experiment::UavAgent& a = **agent;
  std::optional<nn::Vector> actor;
  if (request.actor_params_size() > 0) {
    absl::StatusOr<nn::Vector> p = FromProto(request.actor_params(), "actor_params", a.num_params());
    if (!p.ok()) return p.status();
    actor = *std::move(p);
  }
  absl::StatusOr<experiment::LearnerUpdate> update =
      a.ComputeUpdate(request.epoch(), request.batch(), actor ? &*actor : nullptr);
  if (!update.ok()) return update.status();
  response->set_uav_id(a.id());
  ToProto(update->upload.g, response->mutable_gradient());
  response->set_num_samples(update->upload.num_samples);
  ToProto(update->diagnostics, response->mutable_diagnostics());
  return absl::OkStatus();
}

absl::Status LearnerService::SetActor(const pb::SetActorRequest& request,
                                      pb::SetActorResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  absl::StatusOr<nn::Vector> params =
      FromProto(request.actor_params(), "actor_params", (*agent)->num_params());
  if (!params.ok()) return params.status();
  return (*agent)->SetActor(*params);
}

absl::Status LearnerService::GetFisher(const pb::GetFisherRequest& request,
                                       pb::GetFisherResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  std::optional<nn::Vector> actor;
  if (request.actor_params_size() > 0) {
    absl::StatusOr<nn::Vector> p =
        FromProto(request.actor_params(), "actor_params", (*agent)->num_params());
    if (!p.ok()) return p.status();
    actor = *std::move(p);
  }
  if ((*agent)->num_steps() == 0) {
    return absl::FailedPreconditionError("GetFisher: no step stored in the interval");
  }
  if (actor.has_value()) {
    if (absl::Status s = (*agent)->SetActor(*actor); !s.ok()) return s;
  }
  absl::StatusOr<align::DiagonalFisher> f = (*agent)->FisherContribution();
  if (!f.ok()) return f.status();
  response->set_uav_id((*agent)->id());
  ToProto(f->sum_sq(), response->mutable_sum_sq());
  response->set_count(f->count());
  return absl::OkStatus();
}

absl::Status LearnerService::EndInterval(const pb::EndIntervalRequest& request,
                                         pb::EndIntervalResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  if (request.actor_params_size() > 0) {
    absl::StatusOr<nn::Vector> p =
        FromProto(request.actor_params(), "actor_params", (*agent)->num_params());
    if (!p.ok()) return p.status();
    if (absl::Status s = (*agent)->SetActor(*p); !s.ok()) return s;
  }
  (*agent)->EndInterval();
  return absl::OkStatus();
}

absl::Status LearnerService::GetStatus(const pb::GetLearnerStatusRequest& request,
                                       pb::LearnerStatus* response) {
  absl::MutexLock lock(&mu_);
  response->set_configured(agent_.has_value());
  if (!agent_.has_value()) return absl::OkStatus();
  response->set_uav_id(agent_->id());
  response->set_method(agent_->learner().method().name);
  response->set_num_steps(agent_->num_steps());
  response->set_actions(agent_->actions());
  response->set_updates(agent_->updates());
  return absl::OkStatus();
}

absl::Status LearnerService::SaveState(const pb::SaveLearnerStateRequest& request,
                                      pb::LearnerState* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  absl::StatusOr<std::string> state = (*agent)->SaveState();
  if (!state.ok()) return state.status();
  response->set_uav_id((*agent)->id());
  response->set_state(*std::move(state));
  return absl::OkStatus();
}

absl::Status LearnerService::RestoreState(const pb::LearnerState& request,
                                         pb::RestoreLearnerStateResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::UavAgent*> agent = Configured();
  if (!agent.ok()) return agent.status();
  if (request.uav_id() != (*agent)->id()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "uav_id: %d, this learner is UAV %d (a state restores into its own agent)",
        request.uav_id(), (*agent)->id()));
  }
  return Prefixed((*agent)->RestoreState(request.state()), "state: ");
}

}  // namespace scfl::services
