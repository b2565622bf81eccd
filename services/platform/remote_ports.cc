#include "services/platform/remote_ports.h"

#include <algorithm>
#include <functional>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/strategy.h"
#include "services/common/convert.h"

namespace scfl::services {
namespace {

// Column c of a matrix appended to a repeated field.
void AppendColumn(const Eigen::MatrixXd& m, int c, google::protobuf::RepeatedField<double>* out) {
  const double* col = m.data() + static_cast<ptrdiff_t>(c) * m.rows();
  out->Add(col, col + m.rows());
}

// A reply that does not fit the request: the service answered, but not as the protocol says.
absl::Status BadReply(const std::string& service, const absl::Status& s) {
  return absl::InternalError(absl::StrCat(service, ": unexpected reply: ", s.message()));
}

template <typename T>
absl::Status Take(absl::StatusOr<T> value, const std::string& service, T* out) {
  if (!value.ok()) return BadReply(service, value.status());
  *out = *std::move(value);
  return absl::OkStatus();
}

}  // namespace

// ---------------------------------------------------------------------------------------------

class RemotePorts::Env final : public experiment::EnvPort {
 public:
  Env(EnvApi* env, int num_uavs, int obs_dim, int state_dim)
      : env_(env), n_(num_uavs), obs_dim_(obs_dim), state_dim_(state_dim) {}

  absl::Status Reset(int episode) override {
    pb::ResetRequest request;
    request.set_episode(episode);
    pb::ResetResponse r;
    if (absl::Status s = env_->Reset(request, &r); !s.ok()) return s;
    view_.last = env::StepResult{};
    if (absl::Status s = TakeSwarm(r.observations(), r.state(), r.uav_positions()); !s.ok()) {
      return s;
    }
    Eigen::MatrixXd users;
    if (absl::Status s =
            Take(FromProtoDouble(r.user_positions(), "user_positions", 3), "env", &users);
        !s.ok()) {
      return s;
    }
    view_.user_positions = users.topRows(2);
    return absl::OkStatus();
  }

  absl::Status Step(int t, const std::vector<int>& actions) override {
    request_.Clear();
    request_.set_t(t);
    for (int i = 0; i < static_cast<int>(actions.size()); ++i) {
      pb::UavAction* a = request_.add_actions();
      a->set_uav_id(i);
      a->set_action(actions[i]);
    }
    response_.Clear();
    if (absl::Status s = env_->Step(request_, &response_); !s.ok()) return s;
    return Absorb(response_);
  }

  // The steps the learners took since the last Reset or TakeSteps (EnvService.GetSteps), each
  // absorbed into the view and handed to `on_step`; returns how many.
  absl::StatusOr<int> TakeSteps(
      const std::function<absl::Status(const env::StepResult&)>& on_step) {
    pb::GetStepsResponse steps;
    if (absl::Status s = env_->GetSteps(pb::GetStepsRequest(), &steps); !s.ok()) return s;
    for (const pb::StepResponse& step : steps.steps()) {
      if (absl::Status s = Absorb(step); !s.ok()) return s;
      if (absl::Status s = on_step(view_.last); !s.ok()) return s;
    }
    return steps.steps_size();
  }

  const experiment::EnvView& view() const override { return view_; }

 private:
  EnvApi* env_;
  int n_, obs_dim_, state_dim_;
  // What a reset and a step both give: the observations, the state and the UAVs' positions.
  absl::Status TakeSwarm(const pb::Matrix& observations,
                         const google::protobuf::RepeatedField<double>& state,
                         const pb::Matrix& uav_positions) {
    if (absl::Status s = Take(FromProtoDouble(observations, "observations", obs_dim_, n_), "env",
                              &view_.last.observations);
        !s.ok()) {
      return s;
    }
    if (absl::Status s = Take(FromProtoDouble(state, "state", state_dim_), "env", &view_.last.state);
        !s.ok()) {
      return s;
    }
    return Take(FromProtoDouble(uav_positions, "uav_positions", 3, n_), "env",
                &view_.uav_positions);
  }

  // One step's answer into the view.
  absl::Status Absorb(const pb::StepResponse& r) {
    env::StepResult& last = view_.last;
    if (absl::Status s = TakeSwarm(r.observations(), r.state(), r.uav_positions()); !s.ok()) {
      return s;
    }
    if (absl::Status s = Take(FromProtoDouble(r.rewards(), "rewards", env::kNumObjectives, n_), "env",
                              &last.rewards);
        !s.ok()) {
      return s;
    }
    if (absl::Status s = Take(FromProtoDouble(r.energy_j(), "energy_j", n_), "env", &last.energy_j);
        !s.ok()) {
      return s;
    }
    last.kpis = FromProto(r.kpis());
    last.total_reward = r.total_reward();
    last.violations_boundary = r.violations_boundary();
    last.violations_collision = r.violations_collision();
    last.done = r.done();
    return absl::OkStatus();
  }

  experiment::EnvView view_;
  pb::StepRequest request_;
  pb::StepResponse response_;
};

// ---------------------------------------------------------------------------------------------

class RemotePorts::Agents final : public experiment::AgentsPort {
 public:
  Agents(std::vector<LearnerApi*> learners, Env* env)
      : learners_(std::move(learners)),
        env_(env),
        fan_out_(std::max<int>(0, static_cast<int>(learners_.size()) - 1)) {}

  // Every learner steps the env itself (RunSteps), then the env's log gives the steps.
  absl::Status Rollout(experiment::EnvPort&, int t, int max_steps,
                       const std::function<absl::Status(const env::StepResult&)>& on_step) override {
    const Eigen::MatrixXd& obs = env_->view().last.observations;
    std::vector<int> steps(size());
    if (absl::Status s = ForLearners([&](int i) -> absl::Status {
          pb::RunStepsRequest r;
          r.set_t(t);
          AppendColumn(obs, i, r.mutable_observation());
          r.set_max_steps(max_steps);
          pb::RunStepsResponse out;
          if (absl::Status c = learners_[i]->RunSteps(r, &out); !c.ok()) return c;
          steps[i] = out.steps();
          return absl::OkStatus();
        });
        !s.ok()) {
      return s;
    }
    absl::StatusOr<int> taken = env_->TakeSteps(on_step);
    if (!taken.ok()) return taken.status();
    for (int i = 0; i < size(); ++i) {
      if (steps[i] != *taken) {
        return absl::InternalError(absl::StrCat("learner ", i, ": RunSteps took ", steps[i],
                                                " steps, the env ", *taken));
      }
    }
    return absl::OkStatus();
  }

  absl::StatusOr<std::vector<align::RewardStats>> RewardStats() override {
    std::vector<align::RewardStats> out(size(), align::RewardStats(env::kNumObjectives));
    if (absl::Status s = ForLearners([&](int i) -> absl::Status {
          pb::GetRewardStatsResponse r;
          if (absl::Status c = learners_[i]->GetRewardStats(pb::GetRewardStatsRequest(), &r);
              !c.ok()) {
            return c;
          }
          return Take(FromProto(r.stats(), "stats", env::kNumObjectives), Name(i), &out[i]);
        });
        !s.ok()) {
      return s;
    }
    return out;
  }

  absl::StatusOr<std::vector<nn::Matrix>> Normalise(const align::RewardStats& global) override {
    pb::NormaliseRewardsRequest request;
    ToProto(global, request.mutable_global());
    std::vector<nn::Matrix> out(size());
    if (absl::Status s = ForLearners([&](int i) -> absl::Status {
          pb::NormaliseRewardsResponse r;
          if (absl::Status c = learners_[i]->NormaliseRewards(request, &r); !c.ok()) return c;
          return Take(FromProto(r.rewards(), "rewards", -1, env::kNumObjectives), Name(i),
                      &out[i]);
        });
        !s.ok()) {
      return s;
    }
    return out;
  }

  absl::StatusOr<int> SetAdvantages(const std::vector<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch) override {
    std::vector<int> batches(size());
    if (absl::Status s = ForLearners([&](int i) -> absl::Status {
          pb::SetAdvantagesRequest r;
          ToProto(advantages[i], r.mutable_advantages());
          r.set_clip_epsilon(schedule.clip_epsilon);
          r.set_entropy_coef(schedule.entropy_coef);
          r.set_minibatch(minibatch);
          pb::SetAdvantagesResponse out;
          if (absl::Status c = learners_[i]->SetAdvantages(r, &out); !c.ok()) return c;
          batches[i] = out.num_batches();
          return absl::OkStatus();
        });
        !s.ok()) {
      return s;
    }
    if (std::adjacent_find(batches.begin(), batches.end(), std::not_equal_to<>()) !=
        batches.end()) {
      return absl::InternalError("learners: SetAdvantages returned different batch counts");
    }
    return batches.empty() ? 0 : batches[0];
  }

  absl::Status ComputeUpdates(int epoch, int batch, const nn::Vector* actor,
                              std::vector<align::ClientUpdate>* uploads,
                              std::vector<experiment::LocalDiagnostics>* diagnostics) override {
    const int n = size();
    pb::ComputeUpdateRequest request;
    request.set_epoch(epoch);
    request.set_batch(batch);
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    uploads->assign(n, align::ClientUpdate{});
    diagnostics->assign(n, experiment::LocalDiagnostics{});
    return ForLearners([&](int i) -> absl::Status {
      pb::ComputeUpdateResponse r;
      if (absl::Status c = learners_[i]->ComputeUpdate(request, &r); !c.ok()) return c;
      align::ClientUpdate& u = (*uploads)[i];
      u.client_id = r.uav_id();
      u.num_samples = static_cast<int>(r.num_samples());
      if (absl::Status s = Take(FromProto(r.gradient(), "gradient"), Name(i), &u.g); !s.ok()) {
        return s;
      }
      return Take(FromProto(r.diagnostics(), "diagnostics", i), Name(i), &(*diagnostics)[i]);
    });
  }

  absl::StatusOr<std::vector<align::DiagonalFisher>> Fishers(const nn::Vector* actor) override {
    pb::GetFisherRequest request;
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    std::vector<std::optional<align::DiagonalFisher>> got(size());
    if (absl::Status s = ForLearners([&](int i) -> absl::Status {
          pb::GetFisherResponse r;
          if (absl::Status c = learners_[i]->GetFisher(request, &r); !c.ok()) return c;
          nn::Vector sum;
          if (absl::Status t = Take(FromProto(r.sum_sq(), "sum_sq"), Name(i), &sum); !t.ok()) {
            return t;
          }
          got[i] = align::DiagonalFisher::FromSums(std::move(sum), r.count());
          return absl::OkStatus();
        });
        !s.ok()) {
      return s;
    }
    std::vector<align::DiagonalFisher> out;
    for (auto& f : got) out.push_back(*std::move(f));
    return out;
  }

  absl::Status EndInterval(const nn::Vector* actor) override {
    pb::EndIntervalRequest request;
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    return ForLearners([&](int i) {
      pb::EndIntervalResponse r;
      return learners_[i]->EndInterval(request, &r);
    });
  }

 private:
  int size() const { return static_cast<int>(learners_.size()); }
  static std::string Name(int i) { return absl::StrCat("learner ", i); }
  absl::Status ForLearners(const std::function<absl::Status(int)>& fn) {
    return fan_out_.Run(size(), fn);
  }

  std::vector<LearnerApi*> learners_;
  Env* env_;
  FanOut fan_out_;
};

// ---------------------------------------------------------------------------------------------

class RemotePorts::Server final : public experiment::ServerPort {
 public:
  // The federation was just configured: no interval done, no round applied. The ids the calls
  // carry (federation.proto) follow the counters below, advanced on every applied call, so a
  // retried call repeats its id and is answered without being applied again.
  explicit Server(FederationApi* federation) : f_(federation) {}

  absl::StatusOr<align::RewardStats> MergeStats(
      const std::vector<align::RewardStats>& clients) override {
    pb::MergeRewardStatsRequest request;
    request.set_interval(interval_);
    for (int i = 0; i < static_cast<int>(clients.size()); ++i) {
      pb::ClientRewardStats* c = request.add_clients();
      c->set_uav_id(i);
      ToProto(clients[i], c->mutable_stats());
    }
    pb::MergeRewardStatsResponse r;
    if (absl::Status s = f_->MergeRewardStats(request, &r); !s.ok()) return s;
    align::RewardStats global(env::kNumObjectives);
    if (absl::Status s =
            Take(FromProto(r.global(), "global", env::kNumObjectives), "federation", &global);
        !s.ok()) {
      return s;
    }
    return global;
  }

  absl::StatusOr<experiment::AdvantageSummary> ComputeAdvantages(
      const nn::Matrix& states, const std::vector<nn::Matrix>& rewards, bool done) override {
    pb::ComputeAdvantagesRequest request;
    ToProto(states, request.mutable_states());
    for (int i = 0; i < static_cast<int>(rewards.size()); ++i) {
      pb::ClientRewards* c = request.add_clients();
      c->set_uav_id(i);
      ToProto(rewards[i], c->mutable_rewards());
    }
    request.set_done(done);
    request.set_interval(interval_);
    pb::ComputeAdvantagesResponse r;
    if (absl::Status s = f_->ComputeAdvantages(request, &r); !s.ok()) return s;
    ++interval_;
    if (r.clients_size() != static_cast<int>(rewards.size())) {
      return absl::InternalError(absl::StrCat("federation: ComputeAdvantages returned ",
                                              r.clients_size(), " clients for ", rewards.size()));
    }
    experiment::AdvantageSummary out;
    out.advantages.resize(rewards.size());
    for (int i = 0; i < r.clients_size(); ++i) {
      if (absl::Status s = Take(FromProto(r.clients(i).advantages(), "advantages",
                                          static_cast<int>(rewards[i].rows()), env::kNumObjectives),
                                "federation", &out.advantages[i]);
          !s.ok()) {
        return s;
      }
    }
    out.value_loss_before = r.value_loss_before();
    out.value_loss_after = r.value_loss_after();
    out.critic_steps = r.critic_steps();
    return out;
  }

  absl::StatusOr<experiment::RoundResult> ApplyRound(
      const std::vector<align::ClientUpdate>& uploads,
      const std::vector<experiment::LocalDiagnostics>& diagnostics) override {
    pb::SubmitGradientsRequest request;
    request.set_round(round_);
    for (size_t j = 0; j < uploads.size(); ++j) {
      pb::ClientGradient* c = request.add_clients();
      c->set_uav_id(uploads[j].client_id);
      ToProto(uploads[j].g, c->mutable_gradient());
      c->set_num_samples(uploads[j].num_samples);
      if (j < diagnostics.size()) ToProto(diagnostics[j], c->mutable_diagnostics());
    }
    pb::SubmitGradientsResponse r;
    if (absl::Status s = f_->SubmitGradients(request, &r); !s.ok()) return s;
    ++round_;
    experiment::RoundResult out;
    if (absl::Status s = Take(FromProto(r.actor_params(), "actor_params"), "federation",
                              &out.actor_params);
        !s.ok()) {
      return s;
    }
    out.summary = FromProto(r.summary());
    return out;
  }

  absl::StatusOr<experiment::TaskEndSummary> EndTask(
      const std::string& task, const std::vector<align::DiagonalFisher>& fishers) override {
    pb::EndTaskRequest request;
    request.set_task(task);
    request.set_interval(interval_);
    for (int i = 0; i < static_cast<int>(fishers.size()); ++i) {
      pb::ClientFisher* c = request.add_fishers();
      c->set_uav_id(i);
      ToProto(fishers[i].sum_sq(), c->mutable_sum_sq());
      c->set_count(fishers[i].count());
    }
    pb::EndTaskResponse r;
    if (absl::Status s = f_->EndTask(request, &r); !s.ok()) return s;
    return experiment::TaskEndSummary{.task = r.task(),
                                      .anchor_stored = r.anchor_stored(),
                                      .anchor_norm = r.anchor_norm(),
                                      .anchor_rounds = r.anchor_rounds(),
                                      .num_anchors = r.num_anchors(),
                                      .ewc_consolidated = r.ewc_consolidated(),
                                      .ewc_tasks = r.ewc_tasks(),
                                      .fisher_samples = r.fisher_samples()};
  }

  absl::StatusOr<std::string> Checkpoint() override {
    pb::CheckpointResponse r;
    if (absl::Status s = f_->Checkpoint(pb::CheckpointRequest(), &r); !s.ok()) return s;
    return std::move(*r.mutable_state());
  }

 private:
  FederationApi* f_;
  int64_t interval_ = 0;  // intervals done (MergeRewardStats / ComputeAdvantages / EndTask)
  int64_t round_ = 0;     // rounds applied (SubmitGradients)
};

// ---------------------------------------------------------------------------------------------

class RemotePorts::Planner final : public baselines::CentralPlanner {
 public:
  Planner(FederationApi* federation, bool learns) : f_(federation), learns_(learns) {}

  absl::StatusOr<baselines::PlannerStep> Act(const baselines::SwarmView& view) override {
    return Call(view, false);
  }
  absl::StatusOr<baselines::PlannerStep> Finish(const baselines::SwarmView& view) override {
    return Call(view, true);
  }
  bool learns() const override { return learns_; }
  absl::StatusOr<std::string> Save() const override {
    pb::CheckpointResponse r;
    if (absl::Status s = f_->Checkpoint(pb::CheckpointRequest(), &r); !s.ok()) return s;
    return std::move(*r.mutable_state());
  }
  absl::Status Restore(std::string_view data) override {
    pb::RestoreRequest request;
    request.set_state(std::string(data));
    pb::RestoreResponse r;
    return f_->Restore(request, &r);
  }
  int64_t num_updates() const override {
    pb::FederationStatus status;
    if (!f_->GetStatus(pb::GetFederationStatusRequest(), &status).ok()) return 0;
    return status.maddpg_updates();
  }
  // Resume (core/experiment/resume.h) is embedded-only: the federation's random stream is not
  // carried by its Checkpoint RPC.
  absl::StatusOr<std::string> SaveState() const override {
    return absl::UnimplementedError("resume state: only the embedded mode saves one");
  }
  absl::Status RestoreState(std::string_view) override {
    return absl::UnimplementedError("resume: only the embedded mode resumes");
  }

 private:
  absl::StatusOr<baselines::PlannerStep> Call(const baselines::SwarmView& view, bool finish) {
    request_.Clear();
    request_.set_episode(view.episode);
    request_.set_t(view.t);
    request_.set_feedback_only(finish);
    if (view.observations != nullptr) ToProto(*view.observations, request_.mutable_observations());
    if (view.state != nullptr) ToProto(*view.state, request_.mutable_state());
    if (view.uav_positions != nullptr) ToProto(*view.uav_positions, request_.mutable_uav_positions());
    if (view.user_positions != nullptr) {
      Eigen::MatrixXd xyz = Eigen::MatrixXd::Zero(3, view.user_positions->cols());
      xyz.topRows(2) = *view.user_positions;
      ToProto(xyz, request_.mutable_user_positions());
    }
    if (view.rewards != nullptr) ToProto(*view.rewards, request_.mutable_rewards());
    pb::CentralActResponse r;
    if (absl::Status s = f_->CentralAct(request_, &r); !s.ok()) return s;
    baselines::PlannerStep out;
    out.actions.assign(r.actions().begin(), r.actions().end());
    out.updated = r.updated();
    return out;
  }

  FederationApi* f_;
  bool learns_;
  pb::CentralActRequest request_;
};

// ---------------------------------------------------------------------------------------------

RemotePorts::RemotePorts() = default;
RemotePorts::~RemotePorts() = default;

absl::StatusOr<std::unique_ptr<RemotePorts>> RemotePorts::Configure(
    const experiment::RunConfig& config, const std::string& yaml, const ServiceSet& services) {
  if (services.env == nullptr || services.federation == nullptr) {
    return absl::InvalidArgumentError("the env and federation services are required");
  }
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config.method);
  if (!method.ok()) return method.status();
  const experiment::RunOptions& o = config.run;
  pb::ConfigureEnvRequest env_request;
  env_request.mutable_config()->set_yaml(yaml);
  pb::ConfigureEnvResponse dims;
  if (absl::Status s = services.env->Configure(env_request, &dims); !s.ok()) return s;
  pb::ConfigureFederationRequest fed_request;
  fed_request.mutable_config()->set_yaml(yaml);
  pb::ConfigureFederationResponse fed;
  if (absl::Status s = services.federation->Configure(fed_request, &fed); !s.ok()) return s;
  if (dims.total_episodes() != o.chain.total_episodes() || dims.horizon() != o.env.horizon ||
      dims.num_uavs() != o.env.num_uavs) {
    return absl::FailedPreconditionError(absl::StrCat(
        "env: configured with ", dims.num_uavs(), " UAVs and ", dims.total_episodes(),
        " episodes of ", dims.horizon(), " steps, the run config has ", o.env.num_uavs, ", ",
        o.chain.total_episodes(), " and ", o.env.horizon));
  }
  std::unique_ptr<RemotePorts> p(new RemotePorts());
  p->env_ = std::make_unique<Env>(services.env, dims.num_uavs(), dims.obs_dim(), dims.state_dim());
  p->ports_.env = p->env_.get();
  if (!experiment::UsesAgents(*method)) {
    p->planner_ = std::make_unique<Planner>(services.federation, experiment::Learns(*method));
    p->ports_.planner = p->planner_.get();
    return p;
  }
  const int n = static_cast<int>(services.learners.size());
  if (n != dims.num_uavs()) {
    return absl::InvalidArgumentError(
        absl::StrCat("the run has ", n, " learners for ", dims.num_uavs(), " UAVs"));
  }
  FanOut fan_out(std::max(0, n - 1));
  if (absl::Status s = fan_out.Run(n, [&](int i) {
        pb::JoinRequest join;
        join.set_uav_id(i);
        pb::JoinResponse joined;
        if (absl::Status j = services.federation->Join(join, &joined); !j.ok()) return j;
        pb::ConfigureLearnerRequest request;
        request.mutable_config()->set_yaml(yaml);
        request.set_uav_id(i);
        request.set_env_address(services.env_address);
        *request.mutable_actor_params() = std::move(*joined.mutable_actor_params());
        pb::ConfigureLearnerResponse response;
        return services.learners[i]->Configure(request, &response);
      });
      !s.ok()) {
    return s;
  }
  p->agents_ = std::make_unique<Agents>(services.learners, p->env_.get());
  p->server_ = std::make_unique<Server>(services.federation);
  p->ports_.agents = p->agents_.get();
  p->ports_.server = p->server_.get();
  return p;
}

}  // namespace scfl::services
