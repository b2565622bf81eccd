#include "services/platform/remote_ports.h"

#include <algorithm>
#include <functional>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/synchronization/mutex.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/resume.h"
#include "core/experiment/rollout_envs.h"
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
  Env(EnvApi* env, int num_uavs, int obs_dim, int state_dim, int copies)
      : env_(env), n_(num_uavs), obs_dim_(obs_dim), state_dim_(state_dim), views_(copies) {}

  absl::Status Reset(int episode) override {
    pb::ResetRequest request;
    request.set_episode(episode);
    pb::ResetResponse r;
    if (absl::Status s = env_->Reset(request, &r); !s.ok()) return s;
    if (absl::Status s = CheckCopies(r, copies(), "Reset"); !s.ok()) return BadReply("env", s);
    for (int c = 0; c < copies(); ++c) {
      const pb::ResetResponse& copy = CopyOf(r, c);
      experiment::EnvView& view = views_[c];
      view.last = env::StepResult{};
      if (absl::Status s =
              TakeSwarm(copy.observations(), copy.state(), copy.uav_positions(), &view);
          !s.ok()) {
        return s;
      }
      Eigen::MatrixXd users;
      if (absl::Status s =
              Take(FromProtoDouble(copy.user_positions(), "user_positions", 3), "env", &users);
          !s.ok()) {
        return s;
      }
      view.user_positions = users.topRows(2);
    }
    return absl::OkStatus();
  }

  absl::Status Step(int t, const std::vector<int>& actions) override {
    request_.Clear();
    request_.set_t(t);
    for (int j = 0; j < static_cast<int>(actions.size()); ++j) {
      pb::UavAction* a = request_.add_actions();
      a->set_uav_id(j % n_);
      a->set_copy(j / n_);
      a->set_action(actions[j]);
    }
    response_.Clear();
    if (absl::Status s = env_->Step(request_, &response_); !s.ok()) return s;
    return Absorb(response_);
  }

  // The steps the learners took since the last Reset or TakeSteps (EnvService.GetSteps), each
  // absorbed into the views and then announced to `on_step`; returns how many.
  absl::StatusOr<int> TakeSteps(const std::function<absl::Status()>& on_step) {
    pb::GetStepsResponse steps;
    if (absl::Status s = env_->GetSteps(pb::GetStepsRequest(), &steps); !s.ok()) return s;
    for (const pb::StepResponse& step : steps.steps()) {
      if (absl::Status s = Absorb(step); !s.ok()) return s;
      if (absl::Status s = on_step(); !s.ok()) return s;
    }
    return steps.steps_size();
  }

  int copies() const override { return static_cast<int>(views_.size()); }
  const experiment::EnvView& view(int copy) const override { return views_[copy]; }

 private:
  EnvApi* env_;
  int n_, obs_dim_, state_dim_;
  // What a reset and a step both give: the observations, the state and the UAVs' positions.
  absl::Status TakeSwarm(const pb::Matrix& observations,
                         const google::protobuf::RepeatedField<double>& state,
                         const pb::Matrix& uav_positions, experiment::EnvView* view) {
    if (absl::Status s = Take(FromProtoDouble(observations, "observations", obs_dim_, n_), "env",
                              &view->last.observations);
        !s.ok()) {
      return s;
    }
    if (absl::Status s = Take(FromProtoDouble(state, "state", state_dim_), "env", &view->last.state);
        !s.ok()) {
      return s;
    }
    return Take(FromProtoDouble(uav_positions, "uav_positions", 3, n_), "env",
                &view->uav_positions);
  }

  // One step's answer (every copy's) into the views.
  absl::Status Absorb(const pb::StepResponse& r) {
    if (absl::Status s = CheckCopies(r, copies(), "Step"); !s.ok()) return BadReply("env", s);
    for (int c = 0; c < copies(); ++c) {
      const pb::StepResponse& copy = CopyOf(r, c);
      experiment::EnvView& view = views_[c];
      env::StepResult& last = view.last;
      if (absl::Status s =
              TakeSwarm(copy.observations(), copy.state(), copy.uav_positions(), &view);
          !s.ok()) {
        return s;
      }
      if (absl::Status s = Take(FromProtoDouble(copy.rewards(), "rewards", env::kNumObjectives, n_),
                                "env", &last.rewards);
          !s.ok()) {
        return s;
      }
      if (absl::Status s =
              Take(FromProtoDouble(copy.energy_j(), "energy_j", n_), "env", &last.energy_j);
          !s.ok()) {
        return s;
      }
      last.kpis = FromProto(copy.kpis());
      last.total_reward = copy.total_reward();
      last.violations_boundary = copy.violations_boundary();
      last.violations_collision = copy.violations_collision();
      last.done = copy.done();
    }
    return absl::OkStatus();
  }

  std::vector<experiment::EnvView> views_;
  pb::StepRequest request_;
  pb::StepResponse response_;
};

// ---------------------------------------------------------------------------------------------

class RemotePorts::Agents final : public experiment::AgentsPort {
 public:
  // What a rejoining learner is configured with (ConfigureLearnerRequest), and whether it may be
  // back (ServiceSet::learner_ready).
  struct Rejoining {
    std::string yaml;
    std::string env_address;
    std::function<bool(int)> ready;
  };

  // obs_features: the observation statistics' size (obs_dim with training.normalize_observations,
  // else 0).
  Agents(std::vector<LearnerApi*> learners, Env* env, EnvApi* env_api, Rejoining rejoining,
         int obs_features)
      : obs_features_(obs_features),
        learners_(std::move(learners)),
        env_(env),
        env_api_(env_api),
        rejoining_(std::move(rejoining)),
        env_absent_(learners_.size(), false),
        lost_(learners_.size()),
        fan_out_(std::max<int>(0, static_cast<int>(learners_.size()) - 1)) {}

  // Every learner of `ids` steps the env itself (RunSteps), then the env's log gives the steps.
  // The env hovers the other UAVs; a learner that fails is marked absent at the env at once, so
  // the others' steps go on without it.
  absl::Status Rollout(experiment::EnvPort&, int t, int max_steps, const std::vector<int>& ids,
                       const std::function<absl::Status()>& on_step,
                       experiment::Dropouts* dropped) override {
    std::vector<bool> absent(size(), true);
    for (int i : ids) absent[i] = !lost_[i].ok();  // a lost learner is dropped without a call
    if (absl::Status s = SetEnvAbsent(absent); !s.ok()) return s;
    const int copies = env_->copies();
    std::vector<int> steps(size(), -1);
    absl::Status env_error;  // a SetAbsent the env refused while the rollout ran
    const std::vector<int> answered = Fan(
        ids,
        [&](int i) -> absl::Status {
          pb::RunStepsRequest r;
          r.set_t(t);
          for (int c = 0; c < copies; ++c) {  // o_i(t) of every env copy, copy 0 first
            AppendColumn(env_->view(c).last.observations, i, r.mutable_observation());
          }
          r.set_max_steps(max_steps);
          pb::RunStepsResponse out;
          absl::Status c = learners_[i]->RunSteps(r, &out);
          if (c.ok()) {
            steps[i] = out.steps();
            return c;
          }
          absl::MutexLock lock(&env_mu_);
          std::vector<bool> now = env_absent_;
          now[i] = true;
          if (absl::Status e = SetEnvAbsentLocked(now); !e.ok() && env_error.ok()) env_error = e;
          return c;
        },
        dropped);
    if (!env_error.ok()) return env_error;
    absl::StatusOr<int> taken = env_->TakeSteps(on_step);
    if (!taken.ok()) return taken.status();
    for (int i : answered) {
      if (steps[i] != *taken) {
        dropped->push_back(experiment::Dropout{
            .id = i, .why = absl::InternalError(absl::StrCat(Name(i), ": RunSteps took ", steps[i],
                                                             " steps, the env ", *taken))});
      }
    }
    std::sort(dropped->begin(), dropped->end(),
              [](const experiment::Dropout& a, const experiment::Dropout& b) { return a.id < b.id; });
    return absl::OkStatus();
  }

  absl::StatusOr<experiment::PerAgent<experiment::IntervalStats>> RewardStats(
      const std::vector<int>& ids, experiment::Dropouts* dropped) override {
    std::vector<experiment::IntervalStats> got(size());
    const int obs_features = obs_features_;
    const std::vector<int> answered = Fan(
        ids,
        [&](int i) -> absl::Status {
          pb::GetRewardStatsResponse r;
          if (absl::Status c = learners_[i]->GetRewardStats(pb::GetRewardStatsRequest(), &r);
              !c.ok()) {
            return c;
          }
          if (absl::Status s = Take(FromProto(r.stats(), "stats", env::kNumObjectives), Name(i),
                                    &got[i].rewards);
              !s.ok()) {
            return s;
          }
          if (obs_features == 0) return absl::OkStatus();
          return Take(FromProto(r.obs_stats(), "obs_stats", obs_features), Name(i),
                      &got[i].observations);
        },
        dropped);
    return Collect(answered, std::move(got));
  }

  absl::StatusOr<experiment::PerAgent<nn::Matrix>> Normalise(
      const std::vector<int>& ids, const experiment::IntervalStats& global,
      experiment::Dropouts* dropped) override {
    pb::NormaliseRewardsRequest request;
    ToProto(global.rewards, request.mutable_global());
    if (global.observations.num_objectives() > 0) {
      ToProto(global.observations, request.mutable_global_obs());
    }
    std::vector<nn::Matrix> got(size());
    const std::vector<int> answered = Fan(
        ids,
        [&](int i) -> absl::Status {
          pb::NormaliseRewardsResponse r;
          if (absl::Status c = learners_[i]->NormaliseRewards(request, &r); !c.ok()) return c;
          return Take(FromProto(r.rewards(), "rewards", -1, env::kNumObjectives), Name(i), &got[i]);
        },
        dropped);
    return Collect(answered, std::move(got));
  }

  absl::StatusOr<int> SetAdvantages(const experiment::PerAgent<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch,
                                    experiment::Dropouts* dropped) override {
    std::vector<int> batches(size(), -1);
    std::vector<const nn::Matrix*> of(size(), nullptr);
    for (int j = 0; j < advantages.size(); ++j) of[advantages.ids[j]] = &advantages.values[j];
    const std::vector<int> answered = Fan(
        advantages.ids,
        [&](int i) -> absl::Status {
          pb::SetAdvantagesRequest r;
          ToProto(*of[i], r.mutable_advantages());
          r.set_clip_epsilon(schedule.clip_epsilon);
          r.set_entropy_coef(schedule.entropy_coef);
          r.set_minibatch(minibatch);
          pb::SetAdvantagesResponse out;
          if (absl::Status c = learners_[i]->SetAdvantages(r, &out); !c.ok()) return c;
          batches[i] = out.num_batches();
          return absl::OkStatus();
        },
        dropped);
    for (int i : answered) {
      if (batches[i] != batches[answered.front()]) {
        return absl::InternalError("learners: SetAdvantages returned different batch counts");
      }
    }
    return answered.empty() ? 0 : batches[answered.front()];
  }

  absl::Status ComputeUpdates(const std::vector<int>& ids, int epoch, int batch,
                              const nn::Vector* actor, std::vector<align::ClientUpdate>* uploads,
                              std::vector<experiment::LocalDiagnostics>* diagnostics,
                              experiment::Dropouts* dropped) override {
    pb::ComputeUpdateRequest request;
    request.set_epoch(epoch);
    request.set_batch(batch);
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    std::vector<align::ClientUpdate> u(size());
    std::vector<experiment::LocalDiagnostics> d(size());
    const std::vector<int> answered = Fan(
        ids,
        [&](int i) -> absl::Status {
          pb::ComputeUpdateResponse r;
          if (absl::Status c = learners_[i]->ComputeUpdate(request, &r); !c.ok()) return c;
          u[i].client_id = r.uav_id();
          u[i].num_samples = static_cast<int>(r.num_samples());
          if (absl::Status s = Take(FromProto(r.gradient(), "gradient"), Name(i), &u[i].g);
              !s.ok()) {
            return s;
          }
          return Take(FromProto(r.diagnostics(), "diagnostics", i), Name(i), &d[i]);
        },
        dropped);
    uploads->clear();
    diagnostics->clear();
    for (int i : answered) {
      uploads->push_back(std::move(u[i]));
      diagnostics->push_back(std::move(d[i]));
    }
    return absl::OkStatus();
  }

  absl::StatusOr<experiment::PerAgent<align::DiagonalFisher>> Fishers(
      const std::vector<int>& ids, const nn::Vector* actor,
      experiment::Dropouts* dropped) override {
    pb::GetFisherRequest request;
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    std::vector<std::optional<align::DiagonalFisher>> got(size());
    const std::vector<int> answered = Fan(
        ids,
        [&](int i) -> absl::Status {
          pb::GetFisherResponse r;
          if (absl::Status c = learners_[i]->GetFisher(request, &r); !c.ok()) return c;
          nn::Vector sum;
          if (absl::Status t = Take(FromProto(r.sum_sq(), "sum_sq"), Name(i), &sum); !t.ok()) {
            return t;
          }
          got[i] = align::DiagonalFisher::FromSums(std::move(sum), r.count());
          return absl::OkStatus();
        },
        dropped);
    experiment::PerAgent<align::DiagonalFisher> out{.ids = answered};
    for (int i : answered) out.values.push_back(*std::move(got[i]));
    return out;
  }

  absl::Status EndInterval(const std::vector<int>& ids, const nn::Vector* actor,
                           experiment::Dropouts* dropped) override {
    pb::EndIntervalRequest request;
    if (actor != nullptr) ToProto(*actor, request.mutable_actor_params());
    Fan(
        ids,
        [&](int i) {
          pb::EndIntervalResponse r;
          return learners_[i]->EndInterval(request, &r);
        },
        dropped);
    return absl::OkStatus();
  }

  bool MayRejoin(int id) override { return !rejoining_.ready || rejoining_.ready(id); }

  // A fresh agent at the learner (Configure replaces whatever it held) with the current actor.
  absl::Status Rejoin(int id, const experiment::JoinState& join) override {
    pb::ConfigureLearnerRequest request;
    request.mutable_config()->set_yaml(rejoining_.yaml);
    request.set_uav_id(id);
    request.set_env_address(rejoining_.env_address);
    ToProto(join.actor, request.mutable_actor_params());
    if (join.observations.num_objectives() > 0) {
      ToProto(join.observations, request.mutable_obs_stats());
    }
    pb::ConfigureLearnerResponse response;
    absl::Status s = learners_[id]->Configure(request, &response);
    if (s.ok()) lost_[id] = absl::OkStatus();
    return s;
  }

  // Resume: the agent states of the present learners ("" for an absent one). A learner that
  // fails here is lost: the loop's next call to it reports it dropped at once, without waiting
  // for a connection to a learner that may be stopped (the keepalive already gave up on it).
  absl::StatusOr<std::vector<std::string>> SaveStates(const std::vector<bool>& present) {
    std::vector<std::string> out(size());
    if (absl::Status s = ForAll([&](int i) -> absl::Status {
          if (!present[i]) return absl::OkStatus();
          pb::LearnerState r;
          if (absl::Status c = learners_[i]->SaveState(pb::SaveLearnerStateRequest(), &r); !c.ok()) {
            lost_[i] = c;
            return c;
          }
          out[i] = std::move(*r.mutable_state());
          return absl::OkStatus();
        });
        !s.ok()) {
      return s;
    }
    return out;
  }

  // Resume: every learner with a state restores it, every other one starts afresh with `actor`.
  absl::Status RestoreStates(const std::vector<std::string>& states,
                             const experiment::JoinState& join) {
    return ForAll([&](int i) -> absl::Status {
      if (states[i].empty()) return Rejoin(i, join);
      pb::LearnerState r;
      r.set_uav_id(i);
      r.set_state(states[i]);
      pb::RestoreLearnerStateResponse out;
      return learners_[i]->RestoreState(r, &out);
    });
  }

 private:
  const int obs_features_;
  int size() const { return static_cast<int>(learners_.size()); }
  static std::string Name(int i) { return absl::StrCat("learner ", i); }

  // Runs fn(i) for every i in `ids` concurrently; the ones that fail go to *dropped (ascending
  // id) with their error. Returns the ids that answered, ascending.
  std::vector<int> Fan(const std::vector<int>& ids, const std::function<absl::Status(int)>& fn,
                       experiment::Dropouts* dropped) {
    std::vector<absl::Status> status(ids.size());
    fan_out_
        .Run(static_cast<int>(ids.size()),
             [&](int j) {
               status[j] = lost_[ids[j]].ok() ? fn(ids[j]) : lost_[ids[j]];
               return absl::OkStatus();
             })
        .IgnoreError();
    std::vector<int> answered;
    for (size_t j = 0; j < ids.size(); ++j) {
      if (status[j].ok()) {
        answered.push_back(ids[j]);
      } else {
        dropped->push_back(experiment::Dropout{.id = ids[j], .why = status[j]});
      }
    }
    return answered;
  }
  // Every learner; the first error in id order.
  absl::Status ForAll(const std::function<absl::Status(int)>& fn) { return fan_out_.Run(size(), fn); }

  template <typename T>
  static experiment::PerAgent<T> Collect(const std::vector<int>& answered, std::vector<T> got) {
    experiment::PerAgent<T> out{.ids = answered};
    for (int i : answered) out.values.push_back(std::move(got[i]));
    return out;
  }

  // Tells the env which UAVs are absent (hover) when that changed (EnvService.SetAbsent).
  absl::Status SetEnvAbsent(const std::vector<bool>& absent) {
    absl::MutexLock lock(&env_mu_);
    return SetEnvAbsentLocked(absent);
  }
  absl::Status SetEnvAbsentLocked(const std::vector<bool>& absent)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(env_mu_) {
    if (absent == env_absent_) return absl::OkStatus();
    // Every learner gone: nobody steps, and the loop stops below its quorum (the env needs at
    // least one UAV present, so it is not told).
    if (std::find(absent.begin(), absent.end(), false) == absent.end()) return absl::OkStatus();
    pb::SetAbsentRequest request;
    for (int i = 0; i < size(); ++i) {
      if (absent[i]) request.add_uav_ids(i);
    }
    pb::SetAbsentResponse response;
    if (absl::Status s = env_api_->SetAbsent(request, &response); !s.ok()) return s;
    env_absent_ = absent;
    return absl::OkStatus();
  }

  std::vector<LearnerApi*> learners_;
  Env* env_;
  EnvApi* env_api_;
  Rejoining rejoining_;
  absl::Mutex env_mu_;
  std::vector<bool> env_absent_ ABSL_GUARDED_BY(env_mu_);  // as the env was last told
  // Per learner: the error of a call outside the loop's (SaveStates) that it failed; OK while fine.
  std::vector<absl::Status> lost_;
  FanOut fan_out_;
};

// ---------------------------------------------------------------------------------------------

class RemotePorts::Server final : public experiment::ServerPort {
 public:
  // The federation was just configured: no interval done, no round applied. The ids the calls
  // carry (federation.proto) follow the counters below, advanced on every applied call, so a
  // retried call repeats its id and is answered without being applied again.
  explicit Server(FederationApi* federation) : f_(federation) {}

  absl::StatusOr<experiment::IntervalStats> MergeStats(
      const experiment::PerAgent<experiment::IntervalStats>& clients) override {
    pb::MergeRewardStatsRequest request;
    request.set_interval(interval_);
    int obs_features = 0;
    for (int j = 0; j < clients.size(); ++j) {
      pb::ClientRewardStats* c = request.add_clients();
      c->set_uav_id(clients.ids[j]);
      ToProto(clients.values[j].rewards, c->mutable_stats());
      obs_features = clients.values[j].observations.num_objectives();
      if (obs_features > 0) ToProto(clients.values[j].observations, c->mutable_obs_stats());
    }
    pb::MergeRewardStatsResponse r;
    if (absl::Status s = f_->MergeRewardStats(request, &r); !s.ok()) return s;
    experiment::IntervalStats global;
    if (absl::Status s = Take(FromProto(r.global(), "global", env::kNumObjectives), "federation",
                              &global.rewards);
        !s.ok()) {
      return s;
    }
    if (obs_features == 0) return global;
    if (absl::Status s = Take(FromProto(r.global_obs(), "global_obs", obs_features),
                              "federation", &global.observations);
        !s.ok()) {
      return s;
    }
    return global;
  }

  absl::StatusOr<experiment::AdvantageSummary> ComputeAdvantages(
      const nn::Matrix& states, const experiment::PerAgent<nn::Matrix>& rewards,
      bool done) override {
    pb::ComputeAdvantagesRequest request;
    ToProto(states, request.mutable_states());
    for (int j = 0; j < rewards.size(); ++j) {
      pb::ClientRewards* c = request.add_clients();
      c->set_uav_id(rewards.ids[j]);
      ToProto(rewards.values[j], c->mutable_rewards());
    }
    request.set_done(done);
    request.set_interval(interval_);
    pb::ComputeAdvantagesResponse r;
    if (absl::Status s = f_->ComputeAdvantages(request, &r); !s.ok()) return s;
    ++interval_;
    if (r.clients_size() != rewards.size()) {
      return absl::InternalError(absl::StrCat("federation: ComputeAdvantages returned ",
                                              r.clients_size(), " clients for ", rewards.size()));
    }
    experiment::AdvantageSummary out;
    out.advantages.resize(rewards.size());
    for (int j = 0; j < r.clients_size(); ++j) {
      if (r.clients(j).uav_id() != rewards.ids[j]) {
        return absl::InternalError(absl::StrCat("federation: ComputeAdvantages returned UAV ",
                                                r.clients(j).uav_id(), " for ", rewards.ids[j]));
      }
      if (absl::Status s = Take(FromProto(r.clients(j).advantages(), "advantages",
                                          static_cast<int>(rewards.values[j].rows()),
                                          env::kNumObjectives),
                                "federation", &out.advantages[j]);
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
      const std::string& task,
      const experiment::PerAgent<align::DiagonalFisher>& fishers) override {
    pb::EndTaskRequest request;
    request.set_task(task);
    request.set_interval(interval_);
    for (int j = 0; j < fishers.size(); ++j) {
      pb::ClientFisher* c = request.add_fishers();
      c->set_uav_id(fishers.ids[j]);
      ToProto(fishers.values[j].sum_sq(), c->mutable_sum_sq());
      c->set_count(fishers.values[j].count());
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

  absl::StatusOr<experiment::JoinState> Join(int id) override {
    pb::JoinRequest request;
    request.set_uav_id(id);
    pb::JoinResponse r;
    if (absl::Status s = f_->Join(request, &r); !s.ok()) return s;
    experiment::JoinState join;
    if (absl::Status s =
            Take(FromProto(r.actor_params(), "actor_params"), "federation", &join.actor);
        !s.ok()) {
      return s;
    }
    if (r.has_global_obs()) {
      if (absl::Status s = Take(FromProto(r.global_obs(), "global_obs", r.global_obs().mean_size()),
                                "federation", &join.observations);
          !s.ok()) {
        return s;
      }
    }
    return join;
  }

  // Resume: the federation was restored to a state whose counters are these; the ids go on
  // from them (no lost and no doubled round).
  void ContinueFrom(int64_t interval, int64_t round) {
    interval_ = interval;
    round_ = round;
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
  // The planner's resume state with its random stream (CheckpointRequest.resume).
  absl::StatusOr<std::string> SaveState() const override {
    pb::CheckpointRequest request;
    request.set_resume(true);
    pb::CheckpointResponse r;
    if (absl::Status s = f_->Checkpoint(request, &r); !s.ok()) return s;
    return std::move(*r.mutable_state());
  }
  absl::Status RestoreState(std::string_view data) override {
    pb::RestoreRequest request;
    request.set_state(std::string(data));
    request.set_resume(true);
    pb::RestoreResponse r;
    return f_->Restore(request, &r);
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
  p->federation_ = services.federation;
  p->num_learners_ = static_cast<int>(services.learners.size());
  if (dims.rollout_envs() != experiment::RolloutCopies(config.run, *method)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "env: configured with ", dims.rollout_envs(), " env copies, the run needs ",
        experiment::RolloutCopies(config.run, *method), " (training.rollout_envs)"));
  }
  p->env_ = std::make_unique<Env>(services.env, dims.num_uavs(), dims.obs_dim(), dims.state_dim(),
                                  dims.rollout_envs());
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
  p->agents_ = std::make_unique<Agents>(
      services.learners, p->env_.get(), services.env,
      Agents::Rejoining{.yaml = yaml, .env_address = services.env_address,
                        .ready = services.learner_ready},
      o.normalize_observations ? dims.obs_dim() : 0);
  p->server_ = std::make_unique<Server>(services.federation);
  p->ports_.agents = p->agents_.get();
  p->ports_.server = p->server_.get();
  return p;
}

absl::StatusOr<std::string> RemotePorts::SaveState(const std::vector<bool>& present) const {
  experiment::ComponentStates c;
  if (planner_ != nullptr) {
    absl::StatusOr<std::string> p = planner_->SaveState();
    if (!p.ok()) return p.status();
    c.planner = true;
    c.planner_state = *std::move(p);
    return experiment::SerializeComponents(c);
  }
  absl::StatusOr<std::string> server = server_->Checkpoint();
  if (!server.ok()) return server.status();
  c.server = *std::move(server);
  absl::StatusOr<std::vector<std::string>> agents = agents_->SaveStates(present);
  if (!agents.ok()) return agents.status();
  c.agents = *std::move(agents);
  return experiment::SerializeComponents(c);
}

absl::Status RemotePorts::RestoreState(std::string_view data) {
  const int num_agents = planner_ != nullptr ? 0 : static_cast<int>(num_learners_);
  absl::StatusOr<experiment::ComponentStates> c = experiment::ParseComponents(data, num_agents);
  if (!c.ok()) return c.status();
  if (planner_ != nullptr) return planner_->RestoreState(c->planner_state);
  pb::RestoreRequest request;
  request.set_state(c->server);
  pb::RestoreResponse restored;
  if (absl::Status s = federation_->Restore(request, &restored); !s.ok()) return s;
  server_->ContinueFrom(restored.interval(), restored.round());
  absl::StatusOr<experiment::JoinState> join = server_->Join(0);
  if (!join.ok()) return join.status();
  return agents_->RestoreStates(c->agents, *join);
}

}  // namespace scfl::services
