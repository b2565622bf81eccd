#include "services/env/env_service.h"

#include <chrono>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/experiment/evaluation.h"
#include "core/env/task_chain.h"
#include "core/experiment/scenario.h"
#include "services/common/convert.h"
#include "services/common/grpc_adapter.h"
#include "services/common/server.h"

namespace scfl::services {

EnvService::EnvService(Metrics* metrics, absl::Duration step_timeout)
    : metrics_(metrics), step_timeout_(step_timeout) {}

EnvService::~EnvService() = default;

void EnvService::DropPending(const absl::Status& status) {
  if (pending_ == nullptr) return;
  pending_->finished = true;
  pending_->status = status;
  pending_.reset();
  step_done_.SignalAll();
}

bool EnvService::Complete(const PendingStep& p) const {
  const size_t n = absent_.size();
  for (size_t j = 0; j < p.actions.size(); ++j) {
    if (p.actions[j] < 0 && !absent_[j % n]) return false;  // UAV j % n of copy j / n
  }
  return true;
}

void EnvService::FinishPending() {
  std::shared_ptr<PendingStep> p = pending_;
  for (int& a : p->actions) {
    if (a < 0) a = env::kHoverAction;  // an absent UAV that had not submitted hovers
  }
  p->status = TakeStep(p.get());
  p->finished = true;
  pending_.reset();
  step_done_.SignalAll();
}

absl::Duration EnvService::StepTimeout() const {
  if (step_timeout_ > absl::ZeroDuration()) return step_timeout_;
  return absl::Seconds(2 * config_->federation.learner_deadline_s);
}

absl::Status EnvService::Configure(const pb::ConfigureEnvRequest& request,
                                   pb::ConfigureEnvResponse* response) {
  absl::StatusOr<experiment::RunConfig> config =
      experiment::ParseRunConfig(request.config().yaml());
  if (!config.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("config: ", config.status().message()));
  }
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config->method);
  if (!method.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("config: run.method: ", method.status().message()));
  }
  absl::StatusOr<experiment::RolloutEnvs> envs = experiment::RolloutEnvs::Create(config->run, *method);
  if (!envs.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("config: env: ", envs.status().message()));
  }

  absl::MutexLock lock(&mu_);
  if (pending_ != nullptr) {
    DropPending(absl::AbortedError(absl::StrCat(
        "Step t=", pending_->t, ": dropped, the env was reconfigured while it waited")));
  }
  config_ = std::move(*config);
  envs_.emplace(std::move(*envs));
  reset_ = false;
  episode_ = -1;
  rows_.clear();
  absent_.assign(config_->run.env.num_uavs, false);
  const env::SwarmEnv& env0 = envs_->env(0);

  const env::SwarmConfig& sc = config_->run.env;
  const env::TaskChain& chain = config_->run.chain;
  response->Clear();
  response->set_num_uavs(sc.num_uavs);
  response->set_obs_dim(env0.obs_dim());
  response->set_state_dim(env0.state_dim());
  response->set_num_actions(env::kNumActions);
  response->set_num_objectives(env::kNumObjectives);
  response->set_horizon(sc.horizon);
  response->set_total_episodes(chain.total_episodes());
  for (const env::PhaseSpec& phase : chain.phases) {
    pb::PhaseInfo* p = response->add_phases();
    p->set_name(phase.name);
    p->set_episodes(phase.episodes);
    p->set_num_users(phase.users.num_users);
    p->set_environment(phase.environment);
  }
  response->set_rollout_envs(envs_->copies());
  return absl::OkStatus();
}

absl::Status EnvService::Reset(const pb::ResetRequest& request, pb::ResetResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!config_) return absl::FailedPreconditionError("Reset: not configured (call Configure first)");
  const env::TaskChain& chain = config_->run.chain;
  const int e = request.episode();
  const int copies = envs_->copies();
  if (e < 0 || e >= chain.total_episodes()) {
    return absl::InvalidArgumentError(absl::StrCat("episode: ", e, " not in [0, ",
                                                   chain.total_episodes(), ")"));
  }
  if (e % copies != 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "episode: ", e, " does not start a group of ", copies,
        " episodes (training.rollout_envs = ", copies, ": a multiple of it)"));
  }
  // As every mode starts an episode: the users from EpisodeSeed(run seed, episode), static_kmeans
  // at its centroids (SPEC 8); copy c on episode e + c.
  if (absl::Status s = envs_->Reset(e); !s.ok()) return s;
  if (pending_ != nullptr) {
    DropPending(absl::AbortedError(absl::StrCat(
        "Step t=", pending_->t, ": dropped, the env was reset while it waited")));
  }
  reset_ = true;
  episode_ = e;
  steps_.clear();
  rows_.assign(copies, experiment::EpisodeRow{});
  response->Clear();
  for (int c = 0; c < copies; ++c) {
    const env::PhaseSpec& phase = chain.phases[chain.PhaseOf(e + c)];
    experiment::EpisodeRow& row = rows_[c];
    row.method = config_->method;
    row.seed = config_->run.seed;
    row.phase = phase.name;
    row.episode = e + c;
    row.episode_in_phase = chain.EpisodeInPhase(e + c);
    row.num_users = phase.users.num_users;

    pb::ResetResponse* out = c == 0 ? response : response->add_other_copies();
    out->set_episode(e + c);
    out->set_phase(phase.name);
    out->set_episode_in_phase(row.episode_in_phase);
    out->set_num_users(phase.users.num_users);
    const env::SwarmEnv& env = envs_->env(c);
    const env::StepResult& last = env.last();
    ToProto(last.observations, out->mutable_observations());
    ToProto(last.state, out->mutable_state());
    ToProto(Eigen::MatrixXd(env.uav_positions()), out->mutable_uav_positions());
    const Eigen::Matrix2Xd& users = env.users().positions();
    Eigen::MatrixXd user_xyz = Eigen::MatrixXd::Zero(3, users.cols());
    user_xyz.topRows(2) = users;
    ToProto(user_xyz, out->mutable_user_positions());
    out->set_last_of_phase(row.episode_in_phase == phase.episodes - 1);
  }
  return absl::OkStatus();
}

absl::Status EnvService::TakeStep(PendingStep* pending) {
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = envs_->Step(pending->actions); !s.ok()) return s;  // nothing changed
  if (metrics_ != nullptr) metrics_->RecordEnvStep(SecondsSince(start));
  pb::StepResponse& out = pending->response;
  for (int c = 0; c < envs_->copies(); ++c) {
    const env::SwarmEnv& env = envs_->env(c);
    const env::StepResult& r = env.last();
    experiment::AddStep(r, &rows_[c]);  // the episode's sums, as the loop forms them
    pb::StepResponse& copy = c == 0 ? out : *out.add_other_copies();
    copy.set_t(env.t());
    ToProto(r.observations, copy.mutable_observations());
    ToProto(r.state, copy.mutable_state());
    ToProto(r.rewards, copy.mutable_rewards());
    ToProto(r.kpis, copy.mutable_kpis());
    copy.set_total_reward(r.total_reward);
    ToProto(r.energy_j, copy.mutable_energy_j());
    copy.set_violations_boundary(r.violations_boundary);
    copy.set_violations_collision(r.violations_collision);
    copy.set_done(r.done);
    ToProto(Eigen::MatrixXd(env.uav_positions()), copy.mutable_uav_positions());
    if (r.done) {
      experiment::EpisodeRow row = rows_[c];
      experiment::FinishEpisode(env.t(), &row);
      ToProto(row, env.t(), copy.mutable_episode());
    }
  }
  steps_.push_back(out);
  return absl::OkStatus();
}

absl::Status EnvService::Step(const pb::StepRequest& request, pb::StepResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!reset_) return absl::FailedPreconditionError("Step: no episode started (call Reset first)");
  const int horizon = config_->run.env.horizon;
  const int env_t = envs_->t();
  if (env_t >= horizon) {
    return absl::FailedPreconditionError(absl::StrCat(
        "Step: episode ", episode_, " ended at t=", env_t, " (call Reset for the next one)"));
  }
  if (request.t() != env_t) {
    return absl::InvalidArgumentError(absl::StrCat("t: expected ", env_t,
                                                   " (the env's current step), got ", request.t()));
  }
  if (request.actions_size() == 0) {
    return absl::InvalidArgumentError("actions: empty (expected at least one UAV's action)");
  }
  const int n = config_->run.env.num_uavs;
  const int copies = envs_->copies();
  std::vector<bool> seen(copies * n, false);
  for (int j = 0; j < request.actions_size(); ++j) {
    const pb::UavAction& a = request.actions(j);
    if (a.uav_id() < 0 || a.uav_id() >= n) {
      return absl::InvalidArgumentError(
          absl::StrCat("actions[", j, "].uav_id: ", a.uav_id(), " not in [0, ", n, ")"));
    }
    if (a.action() < 0 || a.action() >= env::kNumActions) {
      return absl::InvalidArgumentError(absl::StrCat("actions[", j, "].action: ", a.action(),
                                                     " not in [0, ", env::kNumActions, ")"));
    }
    if (a.copy() < 0 || a.copy() >= copies) {
      return absl::InvalidArgumentError(
          absl::StrCat("actions[", j, "].copy: ", a.copy(), " not in [0, ", copies,
                       ") (training.rollout_envs = ", copies, " env copies)"));
    }
    const int slot = a.copy() * n + a.uav_id();
    if (seen[slot]) {
      return absl::InvalidArgumentError(absl::StrCat(
          "actions[", j, "].uav_id: UAV ", a.uav_id(),
          copies > 1 ? absl::StrCat(" of copy ", a.copy()) : std::string(),
          " appears twice in the request"));
    }
    if (absent_[a.uav_id()]) {
      return absl::FailedPreconditionError(absl::StrCat(
          "actions[", j, "].uav_id: UAV ", a.uav_id(),
          " is absent (its learner dropped out: it hovers until the driver marks it present)"));
    }
    if (pending_ != nullptr && pending_->actions[slot] >= 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "actions[", j, "].uav_id: UAV ", a.uav_id(),
          copies > 1 ? absl::StrCat(" of copy ", a.copy()) : std::string(),
          " already submitted for t=", pending_->t));
    }
    seen[slot] = true;
  }

  // The request is valid: add it to the step's submissions.
  if (pending_ == nullptr) {
    pending_ = std::make_shared<PendingStep>();
    pending_->t = env_t;
    pending_->actions.assign(copies * n, -1);
  }
  std::shared_ptr<PendingStep> p = pending_;
  for (const pb::UavAction& a : request.actions()) p->actions[a.copy() * n + a.uav_id()] = a.action();
  p->submitted += request.actions_size();

  if (Complete(*p)) {
    FinishPending();
  } else {
    const absl::Duration timeout = StepTimeout();
    const absl::Time deadline = absl::Now() + timeout;
    while (!p->finished) {
      if (step_done_.WaitWithDeadline(&mu_, deadline) && !p->finished) {
        std::vector<int> missing;
        for (int i = 0; i < n; ++i) {
          for (int c = 0; c < copies; ++c) {
            if (p->actions[c * n + i] < 0 && !absent_[i]) {
              missing.push_back(i);
              break;
            }
          }
        }
        p->finished = true;
        p->status = absl::DeadlineExceededError(absl::StrCat(
            "Step t=", p->t, ": no action from UAV", missing.size() == 1 ? " " : "s ",
            absl::StrJoin(missing, ", "), " within ", absl::FormatDuration(timeout),
            " (the step's submissions were dropped)"));
        if (pending_ == p) pending_.reset();
        step_done_.SignalAll();
      }
    }
  }
  if (!p->status.ok()) return p->status;
  *response = p->response;
  return absl::OkStatus();
}

absl::Status EnvService::SetAbsent(const pb::SetAbsentRequest& request,
                                   pb::SetAbsentResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!config_) {
    return absl::FailedPreconditionError("SetAbsent: not configured (call Configure first)");
  }
  const int n = config_->run.env.num_uavs;
  std::vector<bool> absent(n, false);
  for (int j = 0; j < request.uav_ids_size(); ++j) {
    const int id = request.uav_ids(j);
    if (id < 0 || id >= n) {
      return absl::InvalidArgumentError(
          absl::StrCat("uav_ids[", j, "]: ", id, " not in [0, ", n, ")"));
    }
    if (absent[id]) {
      return absl::InvalidArgumentError(
          absl::StrCat("uav_ids[", j, "]: UAV ", id, " appears twice in the request"));
    }
    absent[id] = true;
  }
  if (request.uav_ids_size() == n) {
    return absl::InvalidArgumentError(
        absl::StrCat("uav_ids: all ", n, " UAVs absent; at least one must act"));
  }
  absent_ = std::move(absent);
  response->Clear();
  if (pending_ != nullptr && Complete(*pending_)) {
    FinishPending();
    response->set_step_taken(true);
  }
  response->set_t(reset_ ? envs_->t() : 0);
  return absl::OkStatus();
}

absl::Status EnvService::GetState(const pb::GetStateRequest& request,
                                  pb::GetStateResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!reset_) {
    return absl::FailedPreconditionError("GetState: no episode started (call Reset first)");
  }
  response->Clear();
  response->set_episode(episode_);
  response->set_t(envs_->t());
  ToProto(envs_->env(0).last().state, response->mutable_state());
  return absl::OkStatus();
}

absl::Status EnvService::GetSteps(const pb::GetStepsRequest& request,
                                  pb::GetStepsResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!reset_) {
    return absl::FailedPreconditionError("GetSteps: no episode started (call Reset first)");
  }
  response->Clear();
  response->set_episode(episode_);
  for (pb::StepResponse& step : steps_) response->add_steps()->Swap(&step);
  steps_.clear();
  return absl::OkStatus();
}

absl::Status EnvService::EvaluateDeployment(const pb::EvaluateDeploymentRequest& request,
                                            pb::EvaluateDeploymentResponse* response) {
  // Pure: no env state involved, so no lock.
  absl::StatusOr<std::string> result = experiment::EvaluateScenarioJson(request.scenario_json());
  if (!result.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("scenario_json: ", result.status().message()));
  }
  response->set_result_json(std::move(*result));
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------------------------
// The gRPC adapter.

EnvGrpcService::EnvGrpcService(EnvApi* impl, Metrics* metrics) : impl_(impl), metrics_(metrics) {
  ServeRawStream("Step", &EnvGrpcService::Step);
}

grpc::Status EnvGrpcService::Configure(grpc::ServerContext* context, const pb::ConfigureEnvRequest* request,
                                       pb::ConfigureEnvResponse* response) {
  return ForwardRpc(metrics_, "EnvService", "Configure",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Configure"); !s.ok()) return s;
                      return impl_->Configure(*request, response);
                    });
}

grpc::Status EnvGrpcService::Reset(grpc::ServerContext* context, const pb::ResetRequest* request,
                                   pb::ResetResponse* response) {
  return ForwardRpc(metrics_, "EnvService", "Reset",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Reset"); !s.ok()) return s;
                      return impl_->Reset(*request, response);
                    });
}

grpc::Status EnvGrpcService::Step(grpc::ServerContext* context, RawStream* stream) {
  return ServeStream<pb::StepRequest, pb::StepResponse>(
      metrics_, "EnvService", "Step", context, stream,
      [&](const pb::StepRequest& request, pb::StepResponse* response) {
        std::vector<int> ids;
        for (const pb::UavAction& a : request.actions()) ids.push_back(a.uav_id());
        if (absl::Status s = RequireSelfOrDriver(*context, "Step", ids); !s.ok()) {
          return s;
        }
        return impl_->Step(request, response);
      });
}

grpc::Status EnvGrpcService::SetAbsent(grpc::ServerContext* context,
                                       const pb::SetAbsentRequest* request,
                                       pb::SetAbsentResponse* response) {
  return ForwardRpc(metrics_, "EnvService", "SetAbsent", [&] {
    if (absl::Status s = RequireDriver(*context, "SetAbsent"); !s.ok()) return s;
    return impl_->SetAbsent(*request, response);
  });
}

grpc::Status EnvGrpcService::GetState(grpc::ServerContext* context, const pb::GetStateRequest* request,
                                      pb::GetStateResponse* response) {
  return ForwardRpc(metrics_, "EnvService", "GetState",
                    [&] {
                      if (absl::Status s = RequireAnyCaller(*context); !s.ok()) return s;
                      return impl_->GetState(*request, response);
                    });
}

grpc::Status EnvGrpcService::GetSteps(grpc::ServerContext* context, const pb::GetStepsRequest* request,
                                      pb::GetStepsResponse* response) {
  // The driver's only: GetSteps hands the steps over once (a learner reading them would take them
  // from the driver; issue 24).
  return ForwardRpc(metrics_, "EnvService", "GetSteps",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "GetSteps"); !s.ok()) return s;
                      return impl_->GetSteps(*request, response);
                    });
}

grpc::Status EnvGrpcService::EvaluateDeployment(grpc::ServerContext* context,
                                                const pb::EvaluateDeploymentRequest* request,
                                                pb::EvaluateDeploymentResponse* response) {
  return ForwardRpc(metrics_, "EnvService", "EvaluateDeployment",
                    [&] {
                      if (absl::Status s = RequireAnyCaller(*context); !s.ok()) return s;
                      return impl_->EvaluateDeployment(*request, response);
                    });
}

}  // namespace scfl::services
