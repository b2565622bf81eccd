#include "services/platform/driver.h"

#include <algorithm>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/experiment/method.h"
#include "core/experiment/trainer.h"
#include "core/rl/schedules.h"
#include "services/platform/fan_out.h"

namespace scfl::services {
namespace {

using experiment::LearnerKind;

// Column c of a proto matrix (column-major) appended to `out`.
void AppendColumn(const pb::Matrix& m, int c, google::protobuf::RepeatedField<double>* out) {
  const double* col = m.data().data() + static_cast<ptrdiff_t>(c) * m.rows();
  out->Add(col, col + m.rows());
}

class Run {
 public:
  Run(const experiment::RunConfig& config, const std::string& yaml, const ServiceSet& services,
      const DriverHooks& hooks, const DriverOptions& options, experiment::MethodSpec method)
      : config_(config),
        yaml_(yaml),
        s_(services),
        hooks_(hooks),
        options_(options),
        method_(std::move(method)),
        fan_out_(options.parallel_learners
                     ? std::max<int>(0, static_cast<int>(services.learners.size()) - 1)
                     : 0) {}

  absl::Status Execute();

 private:
  absl::Status Configure();
  absl::Status RunMappoEpisode(const pb::ResetResponse& reset, pb::EpisodeSummary* row);
  absl::Status RunCentralEpisode(const pb::ResetResponse& reset, pb::EpisodeSummary* row);
  absl::Status Federate(const std::vector<const google::protobuf::RepeatedField<double>*>& states,
                        const pb::ResetResponse& reset, bool end_task, pb::EpisodeSummary* row);
  absl::Status EndTask(const std::string& task, std::vector<pb::ClientFisher> fishers);
  absl::Status Step(int t, const pb::StepRequest& request, pb::StepResponse* response);
  // Every learner's Act: all requests out first, then all answers (so remote learners work
  // concurrently without a thread per learner); the first error in UAV order.
  absl::Status ActAll(const std::vector<pb::ActRequest>& requests,
                      std::vector<pb::ActResponse>* responses) {
    const int n = num_learners();
    std::vector<absl::Status> started(n);
    for (int i = 0; i < n; ++i) started[i] = s_.learners[i]->StartAct(requests[i]);
    absl::Status first;
    for (int i = 0; i < n; ++i) {
      absl::Status s = started[i].ok() ? s_.learners[i]->FinishAct(&(*responses)[i]) : started[i];
      if (first.ok() && !s.ok()) first = s;
    }
    return first;
  }
  absl::Status ForLearners(const std::function<absl::Status(int)>& fn) {
    return fan_out_.Run(num_learners(), fn);
  }
  int num_learners() const { return static_cast<int>(s_.learners.size()); }

  const experiment::RunConfig& config_;
  const std::string& yaml_;
  const ServiceSet& s_;
  const DriverHooks& hooks_;
  const DriverOptions& options_;
  experiment::MethodSpec method_;
  FanOut fan_out_;
  int episode_ = 0;
  pb::ConfigureEnvResponse dims_;
  int64_t steps_done_ = 0;  // env steps over the chain, for the schedule (ScheduleAt)
};

absl::Status Run::Configure() {
  pb::ConfigureEnvRequest env_request;
  env_request.mutable_config()->set_yaml(yaml_);
  if (absl::Status s = s_.env->Configure(env_request, &dims_); !s.ok()) return s;
  pb::ConfigureFederationRequest fed_request;
  fed_request.mutable_config()->set_yaml(yaml_);
  pb::ConfigureFederationResponse fed;
  if (absl::Status s = s_.federation->Configure(fed_request, &fed); !s.ok()) return s;
  if (dims_.total_episodes() != config_.trainer.chain.total_episodes() ||
      dims_.horizon() != config_.trainer.env.horizon) {
    return absl::FailedPreconditionError(absl::StrCat(
        "env: configured with ", dims_.total_episodes(), " episodes of ", dims_.horizon(),
        " steps, the run config has ", config_.trainer.chain.total_episodes(), " of ",
        config_.trainer.env.horizon));
  }
  if (method_.learner != LearnerKind::kMappo) return absl::OkStatus();
  if (num_learners() != dims_.num_uavs()) {
    return absl::InvalidArgumentError(absl::StrCat("the run has ", num_learners(),
                                                   " learners for ", dims_.num_uavs(), " UAVs"));
  }
  return ForLearners([&](int i) {
    pb::JoinRequest join;
    join.set_uav_id(i);
    pb::JoinResponse joined;
    if (absl::Status s = s_.federation->Join(join, &joined); !s.ok()) return s;
    pb::ConfigureLearnerRequest request;
    request.mutable_config()->set_yaml(yaml_);
    request.set_uav_id(i);
    *request.mutable_actor_params() = std::move(*joined.mutable_actor_params());
    pb::ConfigureLearnerResponse response;
    return s_.learners[i]->Configure(request, &response);
  });
}

absl::Status Run::Execute() {
  if (absl::Status s = Configure(); !s.ok()) return s;
  for (int e = 0; e < dims_.total_episodes(); ++e) {
    pb::ResetRequest reset_request;
    reset_request.set_episode(e);
    pb::ResetResponse reset;
    episode_ = e;
    if (absl::Status s = s_.env->Reset(reset_request, &reset); !s.ok()) return s;
    pb::EpisodeSummary row;
    absl::Status s = method_.learner == LearnerKind::kMappo ? RunMappoEpisode(reset, &row)
                                                            : RunCentralEpisode(reset, &row);
    if (!s.ok()) return s;
    if (hooks_.on_episode) {
      if (absl::Status h = hooks_.on_episode(row); !h.ok()) return h;
    }
  }
  return absl::OkStatus();
}

absl::Status Run::Step(int t, const pb::StepRequest& request, pb::StepResponse* response) {
  if (absl::Status s = s_.env->Step(request, response); !s.ok()) return s;
  ++steps_done_;
  if (hooks_.on_step) hooks_.on_step(episode_, t);
  return absl::OkStatus();
}

absl::Status Run::RunMappoEpisode(const pb::ResetResponse& reset, pb::EpisodeSummary* row) {
  const int n = num_learners();
  const int horizon = dims_.horizon();
  const int interval = config_.trainer.interval;
  // The interval's global states s(t0) .. s(t): the reset's, then every step's.
  std::vector<const google::protobuf::RepeatedField<double>*> states = {&reset.state()};
  const pb::Matrix* obs = &reset.observations();
  const pb::StepResponse* last = nullptr;    // the step whose rewards are not yet delivered
  std::vector<pb::ActRequest> act(n);
  std::vector<pb::ActResponse> acted(n);
  // An interval's states live until it is federated: keep its step responses.
  std::vector<std::unique_ptr<pb::StepResponse>> interval_steps;
  int in_interval = 0;
  auto feedback = [&](int i, pb::ActRequest* r) {
    if (last == nullptr) return;
    pb::Feedback* f = r->mutable_feedback();
    AppendColumn(last->rewards(), i, f->mutable_raw_reward());
    f->set_done(last->done());
  };
  for (int t = 0; t < horizon; ++t) {
    for (int i = 0; i < n; ++i) {
      act[i].Clear();
      feedback(i, &act[i]);
      AppendColumn(*obs, i, act[i].mutable_observation());
    }
    if (absl::Status s = ActAll(act, &acted); !s.ok()) return s;
    pb::StepRequest step_request;
    step_request.set_t(t);
    for (int i = 0; i < n; ++i) {
      pb::UavAction* a = step_request.add_actions();
      a->set_uav_id(i);
      a->set_action(acted[i].action());
    }
    auto step = std::make_unique<pb::StepResponse>();
    if (absl::Status st = Step(t, step_request, step.get()); !st.ok()) return st;
    ++in_interval;
    last = step.get();
    states.push_back(&step->state());
    obs = &step->observations();
    const bool done = step->done();
    const bool episode_end = done || t + 1 == horizon;
    interval_steps.push_back(std::move(step));
    if (in_interval == interval || episode_end) {
      // Deliver the last step's rewards, then federate.
      for (int i = 0; i < n; ++i) {
        act[i].Clear();
        feedback(i, &act[i]);
      }
      if (absl::Status fb = ActAll(act, &acted); !fb.ok()) return fb;
      last = nullptr;
      if (absl::Status f = Federate(states, reset, episode_end && reset.last_of_phase(), row);
          !f.ok()) {
        return f;
      }
      // The next interval starts from the current state; keep only the step that holds it.
      std::unique_ptr<pb::StepResponse> keep = std::move(interval_steps.back());
      interval_steps.clear();
      interval_steps.push_back(std::move(keep));
      states = {&interval_steps.back()->state()};
      obs = &interval_steps.back()->observations();
      in_interval = 0;
    }
    if (done) {
      const int32_t r = row->rounds();
      *row = interval_steps.back()->episode();
      row->set_rounds(r);
      return absl::OkStatus();
    }
  }
  return absl::FailedPreconditionError(
      absl::StrCat("env: episode ", reset.episode(), " did not end within the horizon ", horizon));
}

absl::Status Run::Federate(const std::vector<const google::protobuf::RepeatedField<double>*>& states,
                           const pb::ResetResponse& reset, bool end_task, pb::EpisodeSummary* row) {
  const int n = num_learners();
  // GDPO statistics (eq. 17).
  std::vector<pb::GetRewardStatsResponse> local(n);
  if (absl::Status s = ForLearners([&](int i) {
        return s_.learners[i]->GetRewardStats(pb::GetRewardStatsRequest(), &local[i]);
      });
      !s.ok()) {
    return s;
  }
  pb::MergeRewardStatsRequest merge;
  for (int i = 0; i < n; ++i) {
    pb::ClientRewardStats* c = merge.add_clients();
    c->set_uav_id(i);
    *c->mutable_stats() = std::move(*local[i].mutable_stats());
  }
  pb::MergeRewardStatsResponse global;
  if (absl::Status s = s_.federation->MergeRewardStats(merge, &global); !s.ok()) return s;
  pb::NormaliseRewardsRequest normalise;
  *normalise.mutable_global() = global.global();
  std::vector<pb::NormaliseRewardsResponse> normalised(n);
  if (absl::Status s = ForLearners([&](int i) {
        return s_.learners[i]->NormaliseRewards(normalise, &normalised[i]);
      });
      !s.ok()) {
    return s;
  }
  // Advantages on the interval's global states (episode ends are time limits: bootstrap).
  pb::ComputeAdvantagesRequest adv_request;
  pb::Matrix* sm = adv_request.mutable_states();
  sm->set_rows(dims_.state_dim());
  sm->set_cols(static_cast<int>(states.size()));
  sm->mutable_data()->Reserve(dims_.state_dim() * static_cast<int>(states.size()));
  for (const auto* st : states) sm->mutable_data()->Add(st->begin(), st->end());
  for (int i = 0; i < n; ++i) {
    pb::ClientRewards* c = adv_request.add_clients();
    c->set_uav_id(i);
    *c->mutable_rewards() = std::move(*normalised[i].mutable_rewards());
  }
  adv_request.set_done(false);
  pb::ComputeAdvantagesResponse adv;
  if (absl::Status s = s_.federation->ComputeAdvantages(adv_request, &adv); !s.ok()) return s;
  if (adv.clients_size() != n) {
    return absl::InternalError(absl::StrCat("federation: ComputeAdvantages returned ",
                                            adv.clients_size(), " clients for ", n));
  }
  std::vector<pb::SetAdvantagesResponse> batches(n);
  // The same schedule as the embedded Trainer (experiment::ScheduleAt).
  const rl::RoundSchedule schedule =
      experiment::ScheduleAt(config_.trainer, reset.episode(), steps_done_);
  if (absl::Status s = ForLearners([&](int i) {
        pb::SetAdvantagesRequest r;
        *r.mutable_advantages() = adv.clients(i).advantages();
        r.set_clip_epsilon(schedule.clip_epsilon);
        r.set_entropy_coef(schedule.entropy_coef);
        r.set_minibatch(config_.trainer.minibatch);
        return s_.learners[i]->SetAdvantages(r, &batches[i]);
      });
      !s.ok()) {
    return s;
  }
  const int num_batches = batches[0].num_batches();
  std::vector<pb::ComputeUpdateResponse> updates(n);
  pb::SetActorRequest broadcast;
  for (int epoch = 0; epoch < config_.trainer.epochs; ++epoch) {
    for (int b = 0; b < num_batches; ++b) {
      if (absl::Status s = ForLearners([&](int i) {
            pb::ComputeUpdateRequest r;
            r.set_epoch(epoch);
            r.set_batch(b);
            return s_.learners[i]->ComputeUpdate(r, &updates[i]);
          });
          !s.ok()) {
        return s;
      }
      pb::SubmitGradientsRequest submit;
      for (int i = 0; i < n; ++i) {
        pb::ClientGradient* c = submit.add_clients();
        c->set_uav_id(updates[i].uav_id());
        *c->mutable_gradient() = std::move(*updates[i].mutable_gradient());
        c->set_num_samples(updates[i].num_samples());
        *c->mutable_diagnostics() = std::move(*updates[i].mutable_diagnostics());
      }
      pb::SubmitGradientsResponse round;
      if (absl::Status s = s_.federation->SubmitGradients(submit, &round); !s.ok()) return s;
      *broadcast.mutable_actor_params() = std::move(*round.mutable_actor_params());
      if (absl::Status s = ForLearners([&](int i) {
            pb::SetActorResponse r;
            return s_.learners[i]->SetActor(broadcast, &r);
          });
          !s.ok()) {
        return s;
      }
      row->set_rounds(row->rounds() + 1);
      if (hooks_.on_round) {
        if (absl::Status s = hooks_.on_round(reset.episode(), reset.phase(), round.summary());
            !s.ok()) {
          return s;
        }
      }
    }
  }
  if (end_task) {
    std::vector<pb::ClientFisher> fishers;
    if (method_.ewc) {
      std::vector<pb::GetFisherResponse> f(n);
      if (absl::Status s = ForLearners([&](int i) {
            return s_.learners[i]->GetFisher(pb::GetFisherRequest(), &f[i]);
          });
          !s.ok()) {
        return s;
      }
      for (int i = 0; i < n; ++i) {
        pb::ClientFisher c;
        c.set_uav_id(i);
        *c.mutable_sum_sq() = std::move(*f[i].mutable_sum_sq());
        c.set_count(f[i].count());
        fishers.push_back(std::move(c));
      }
    }
    if (absl::Status s = EndTask(reset.phase(), std::move(fishers)); !s.ok()) return s;
  }
  return ForLearners([&](int i) {
    pb::EndIntervalResponse r;
    return s_.learners[i]->EndInterval(pb::EndIntervalRequest(), &r);
  });
}

absl::Status Run::EndTask(const std::string& task, std::vector<pb::ClientFisher> fishers) {
  std::string checkpoint;
  if (method_.learner == LearnerKind::kMappo) {
    pb::EndTaskRequest request;
    request.set_task(task);
    for (pb::ClientFisher& f : fishers) *request.add_fishers() = std::move(f);
    pb::EndTaskResponse response;
    if (absl::Status s = s_.federation->EndTask(request, &response); !s.ok()) return s;
  }
  if (method_.learner != LearnerKind::kStaticKmeans) {
    pb::CheckpointResponse ckpt;
    if (absl::Status s = s_.federation->Checkpoint(pb::CheckpointRequest(), &ckpt); !s.ok()) {
      return s;
    }
    checkpoint = std::move(*ckpt.mutable_state());
  }
  if (hooks_.on_task_end) return hooks_.on_task_end(task, checkpoint);
  return absl::OkStatus();
}

absl::Status Run::RunCentralEpisode(const pb::ResetResponse& reset, pb::EpisodeSummary* row) {
  int rounds = 0;
  pb::StepResponse step;
  const pb::StepResponse* last = nullptr;
  for (int t = 0; t < dims_.horizon(); ++t) {
    pb::CentralActRequest request;
    request.set_episode(reset.episode());
    request.set_t(t);
    if (last == nullptr) {
      *request.mutable_observations() = reset.observations();
      *request.mutable_state() = reset.state();
      *request.mutable_uav_positions() = reset.uav_positions();
      *request.mutable_user_positions() = reset.user_positions();
    } else {
      *request.mutable_rewards() = last->rewards();
      *request.mutable_observations() = last->observations();
      *request.mutable_state() = last->state();
      *request.mutable_uav_positions() = last->uav_positions();
    }
    pb::CentralActResponse actions;
    if (absl::Status s = s_.federation->CentralAct(request, &actions); !s.ok()) return s;
    rounds += actions.updated() ? 1 : 0;
    if (actions.actions_size() != dims_.num_uavs()) {
      return absl::InternalError(absl::StrCat("federation: CentralAct returned ",
                                              actions.actions_size(), " actions for ",
                                              dims_.num_uavs(), " UAVs"));
    }
    pb::StepRequest step_request;
    step_request.set_t(t);
    for (int i = 0; i < dims_.num_uavs(); ++i) {
      pb::UavAction* a = step_request.add_actions();
      a->set_uav_id(i);
      a->set_action(actions.actions(i));
    }
    if (absl::Status s = Step(t, step_request, &step); !s.ok()) return s;
    last = &step;
    if (step.done()) break;
  }
  if (last == nullptr || !last->done()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "env: episode ", reset.episode(), " did not end within the horizon ", dims_.horizon()));
  }
  // The last step's outcome (Fed-MADDPG stores it and updates).
  pb::CentralActRequest request;
  request.set_episode(reset.episode());
  request.set_t(dims_.horizon());
  request.set_feedback_only(true);
  *request.mutable_rewards() = step.rewards();
  *request.mutable_observations() = step.observations();
  *request.mutable_state() = step.state();
  *request.mutable_uav_positions() = step.uav_positions();
  pb::CentralActResponse response;
  if (absl::Status s = s_.federation->CentralAct(request, &response); !s.ok()) return s;
  rounds += response.updated() ? 1 : 0;
  *row = step.episode();
  row->set_rounds(rounds);
  if (reset.last_of_phase()) return EndTask(reset.phase(), {});
  return absl::OkStatus();
}

}  // namespace

absl::Status RunChain(const experiment::RunConfig& config, const std::string& config_yaml,
                      const ServiceSet& services, const DriverHooks& hooks,
                      const DriverOptions& options) {
  if (services.env == nullptr || services.federation == nullptr) {
    return absl::InvalidArgumentError("RunChain: the env and federation services are required");
  }
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config.method);
  if (!method.ok()) return method.status();
  Run run(config, config_yaml, services, hooks, options, *std::move(method));
  return run.Execute();
}

}  // namespace scfl::services
