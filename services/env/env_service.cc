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
  for (size_t i = 0; i < p.actions.size(); ++i) {
    if (p.actions[i] < 0 && !absent_[i]) return false;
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
  absl::StatusOr<env::SwarmEnv> env = env::SwarmEnv::Create(config->run.env);
  if (!env.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("config: env: ", env.status().message()));
  }

  absl::MutexLock lock(&mu_);
  if (pending_ != nullptr) {
    DropPending(absl::AbortedError(absl::StrCat(
        "Step t=", pending_->t, ": dropped, the env was reconfigured while it waited")));
  }
  config_ = std::move(*config);
  env_.emplace(std::move(*env));
  reset_ = false;
  episode_ = -1;
  row_ = experiment::EpisodeRow{};
  absent_.assign(config_->run.env.num_uavs, false);

  const env::SwarmConfig& sc = config_->run.env;
  const env::TaskChain& chain = config_->run.chain;
  response->Clear();
  response->set_num_uavs(sc.num_uavs);
  response->set_obs_dim(env_->obs_dim());
  response->set_state_dim(env_->state_dim());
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
  return absl::OkStatus();
}

absl::Status EnvService::Reset(const pb::ResetRequest& request, pb::ResetResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!config_) return absl::FailedPreconditionError("Reset: not configured (call Configure first)");
  const env::TaskChain& chain = config_->run.chain;
  const int e = request.episode();
  if (e < 0 || e >= chain.total_episodes()) {
    return absl::InvalidArgumentError(absl::StrCat("episode: ", e, " not in [0, ",
                                                   chain.total_episodes(), ")"));
  }
  const env::PhaseSpec& phase = chain.phases[chain.PhaseOf(e)];
  // As every mode starts an episode: the users from EpisodeSeed(run seed, episode).
  // StartEpisode also places static_kmeans at its centroids (SPEC 8).
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config_->method);
  if (!method.ok()) return method.status();
  if (absl::Status s = experiment::StartEpisode(config_->run, *method,
                                                env::EpisodeSeed(config_->run.seed, e), phase,
                                                *env_);
      !s.ok()) {
    return s;
  }
  if (pending_ != nullptr) {
    DropPending(absl::AbortedError(absl::StrCat(
        "Step t=", pending_->t, ": dropped, the env was reset while it waited")));
  }
  reset_ = true;
  episode_ = e;
  steps_.clear();
  row_ = experiment::EpisodeRow{};
  row_.method = config_->method;
  row_.seed = config_->run.seed;
  row_.phase = phase.name;
  row_.episode = e;
  row_.episode_in_phase = chain.EpisodeInPhase(e);
  row_.num_users = phase.users.num_users;

  response->Clear();
  response->set_episode(e);
  response->set_phase(phase.name);
  response->set_episode_in_phase(row_.episode_in_phase);
  response->set_num_users(phase.users.num_users);
  const env::StepResult& last = env_->last();
  ToProto(last.observations, response->mutable_observations());
  ToProto(last.state, response->mutable_state());
  ToProto(Eigen::MatrixXd(env_->uav_positions()), response->mutable_uav_positions());
  const Eigen::Matrix2Xd& users = env_->users().positions();
  Eigen::MatrixXd user_xyz = Eigen::MatrixXd::Zero(3, users.cols());
  user_xyz.topRows(2) = users;
  ToProto(user_xyz, response->mutable_user_positions());
  response->set_last_of_phase(row_.episode_in_phase == phase.episodes - 1);
  return absl::OkStatus();
}

absl::Status EnvService::TakeStep(PendingStep* pending) {
  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<const env::StepResult*> step = env_->Step(pending->actions);
  if (!step.ok()) return step.status();  // the env changed nothing
  if (metrics_ != nullptr) metrics_->RecordEnvStep(SecondsSince(start));
  const env::StepResult& r = **step;
  experiment::AddStep(r, &row_);  // the episode's sums, as the Trainer forms them

  pb::StepResponse& out = pending->response;
  out.set_t(env_->t());
  ToProto(r.observations, out.mutable_observations());
  ToProto(r.state, out.mutable_state());
  ToProto(r.rewards, out.mutable_rewards());
  ToProto(r.kpis, out.mutable_kpis());
  out.set_total_reward(r.total_reward);
  ToProto(r.energy_j, out.mutable_energy_j());
  out.set_violations_boundary(r.violations_boundary);
  out.set_violations_collision(r.violations_collision);
  out.set_done(r.done);
  ToProto(Eigen::MatrixXd(env_->uav_positions()), out.mutable_uav_positions());
  if (r.done) {
    experiment::EpisodeRow row = row_;
    experiment::FinishEpisode(env_->t(), &row);
    ToProto(row, env_->t(), out.mutable_episode());
  }
  steps_.push_back(out);
  return absl::OkStatus();
}

absl::Status EnvService::Step(const pb::StepRequest& request, pb::StepResponse* response) {
  absl::MutexLock lock(&mu_);
  if (!reset_) return absl::FailedPreconditionError("Step: no episode started (call Reset first)");
  const int horizon = config_->run.env.horizon;
  if (env_->t() >= horizon) {
    return absl::FailedPreconditionError(absl::StrCat(
        "Step: episode ", episode_, " ended at t=", env_->t(), " (call Reset for the next one)"));
  }
  if (request.t() != env_->t()) {
    return absl::InvalidArgumentError(absl::StrCat("t: expected ", env_->t(),
                                                   " (the env's current step), got ", request.t()));
  }
  if (request.actions_size() == 0) {
    return absl::InvalidArgumentError("actions: empty (expected at least one UAV's action)");
  }
  const int n = env_->num_uavs();
  std::vector<bool> seen(n, false);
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
    if (seen[a.uav_id()]) {
      return absl::InvalidArgumentError(absl::StrCat("actions[", j, "].uav_id: UAV ", a.uav_id(),
                                                     " appears twice in the request"));
    }
    if (absent_[a.uav_id()]) {
      return absl::FailedPreconditionError(absl::StrCat(
          "actions[", j, "].uav_id: UAV ", a.uav_id(),
          " is absent (its learner dropped out: it hovers until the driver marks it present)"));
    }
    if (pending_ != nullptr && pending_->actions[a.uav_id()] >= 0) {
      return absl::InvalidArgumentError(absl::StrCat("actions[", j, "].uav_id: UAV ", a.uav_id(),
                                                     " already submitted for t=", pending_->t));
    }
    seen[a.uav_id()] = true;
  }

  // The request is valid: add it to the step's submissions.
  if (pending_ == nullptr) {
    pending_ = std::make_shared<PendingStep>();
    pending_->t = env_->t();
    pending_->actions.assign(n, -1);
  }
  std::shared_ptr<PendingStep> p = pending_;
  for (const pb::UavAction& a : request.actions()) p->actions[a.uav_id()] = a.action();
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
          if (p->actions[i] < 0 && !absent_[i]) missing.push_back(i);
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
  response->set_t(reset_ ? env_->t() : 0);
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
  response->set_t(env_->t());
  ToProto(env_->last().state, response->mutable_state());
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
