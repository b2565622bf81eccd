#include "core/experiment/embedded.h"

#include <algorithm>
#include <utility>

#include "core/common/fan_out.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/resume.h"
#include "core/experiment/rollout_envs.h"
#include "core/experiment/strategy.h"
#include "core/nn/serialize.h"

namespace scfl::experiment {

class EmbeddedRun::Env final : public EnvPort {
 public:
  explicit Env(RolloutEnvs envs) : envs_(std::move(envs)), views_(envs_.copies()) {}

  absl::Status Reset(int episode) override {
    if (absl::Status s = envs_.Reset(episode); !s.ok()) return s;
    for (int c = 0; c < envs_.copies(); ++c) {
      const env::SwarmEnv& e = envs_.env(c);
      views_[c].last = e.last();
      views_[c].uav_positions = e.uav_positions();
      views_[c].user_positions = e.users().positions();
    }
    return absl::OkStatus();
  }
  absl::Status Step(int, const std::vector<int>& actions) override {
    if (absl::Status s = envs_.Step(actions); !s.ok()) return s;
    for (int c = 0; c < envs_.copies(); ++c) {
      views_[c].last = envs_.env(c).last();
      views_[c].uav_positions = envs_.env(c).uav_positions();
    }
    return absl::OkStatus();
  }
  int copies() const override { return envs_.copies(); }
  const EnvView& view(int copy) const override { return views_[copy]; }

 private:
  RolloutEnvs envs_;
  std::vector<EnvView> views_;
};

// The agents of this process: objects, never absent on their own (their errors stop the run), so
// a drop-out happens only when the loop's ids leave an agent out (tests; the same hover and
// rejoin rules as the gRPC binding).
class EmbeddedRun::Agents final : public AgentsPort {
 public:
  Agents(const RunOptions& options, const MethodSpec& method, std::vector<UavAgent> agents)
      : options_(options),
        method_(method),
        agents_(std::move(agents)),
        pool_(std::max(0, static_cast<int>(agents_.size()) - 1)) {}

  absl::Status Rollout(EnvPort& env, int t, int max_steps, const std::vector<int>& ids,
                       const std::function<absl::Status()>& on_step, Dropouts*) override {
    const int n = static_cast<int>(agents_.size());
    const int copies = env.copies();
    actions_.assign(copies * n, env::kHoverAction);  // an agent not in `ids` hovers
    for (int k = 0; k < max_steps; ++k, ++t) {
      for (int i : ids) {
        obs_.resize(env.view(0).last.observations.rows(), copies);
        for (int c = 0; c < copies; ++c) {
          obs_.col(c) = env.view(c).last.observations.col(i).cast<nn::Scalar>();
        }
        absl::StatusOr<const std::vector<Action>*> a =
            agents_[i].StepCopies(nullptr, false, &obs_, false);
        if (!a.ok()) return a.status();
        for (int c = 0; c < copies; ++c) actions_[c * n + i] = (**a)[c].action;
      }
      if (absl::Status s = env.Step(t, actions_); !s.ok()) return s;
      const bool done = env.view(0).last.done;
      for (int i : ids) {
        reward_.resize(env.view(0).last.rewards.rows(), copies);
        for (int c = 0; c < copies; ++c) {
          reward_.col(c) = env.view(c).last.rewards.col(i).cast<nn::Scalar>();
        }
        absl::StatusOr<const std::vector<Action>*> a =
            agents_[i].StepCopies(&reward_, done, nullptr, false);
        if (!a.ok()) return a.status();
      }
      if (absl::Status s = on_step(); !s.ok()) return s;
      if (done) break;
    }
    return absl::OkStatus();
  }
  absl::StatusOr<PerAgent<IntervalStats>> RewardStats(const std::vector<int>& ids,
                                                      Dropouts*) override {
    PerAgent<IntervalStats> out{.ids = ids};
    for (int i : ids) {
      out.values.push_back(IntervalStats{.rewards = agents_[i].LocalRewardStats(),
                                         .observations = agents_[i].LocalObservationStats()});
    }
    return out;
  }
  absl::StatusOr<PerAgent<nn::Matrix>> Normalise(const std::vector<int>& ids,
                                                 const IntervalStats& global,
                                                 Dropouts*) override {
    PerAgent<nn::Matrix> out{.ids = ids};
    for (int i : ids) {
      absl::StatusOr<nn::Matrix> z = agents_[i].NormalisedRewards(global.rewards);
      if (!z.ok()) return z.status();
      out.values.push_back(*std::move(z));
    }
    if (options_.normalize_observations) {
      for (int i : ids) {
        if (absl::Status s = agents_[i].SetObservationStats(global.observations); !s.ok()) {
          return s;
        }
      }
    }
    return out;
  }
  absl::StatusOr<int> SetAdvantages(const PerAgent<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch,
                                    Dropouts*) override {
    int num_batches = 0;
    for (int j = 0; j < advantages.size(); ++j) {
      absl::StatusOr<int> b =
          agents_[advantages.ids[j]].SetAdvantages(advantages.values[j], schedule, minibatch);
      if (!b.ok()) return b.status();
      num_batches = *b;
    }
    return num_batches;
  }
  // The round's gradients, the agents on a small thread pool (each touches only its own state, so
  // the results do not depend on it).
  absl::Status ComputeUpdates(const std::vector<int>& ids, int epoch, int batch,
                              const nn::Vector* actor, std::vector<align::ClientUpdate>* uploads,
                              std::vector<LocalDiagnostics>* diagnostics, Dropouts*) override {
    const int n = static_cast<int>(ids.size());
    uploads->resize(n);
    diagnostics->resize(n);
    return pool_.Run(n, [&](int j) -> absl::Status {
      absl::StatusOr<LearnerUpdate> u = agents_[ids[j]].ComputeUpdate(epoch, batch, actor);
      if (!u.ok()) return u.status();
      (*uploads)[j] = std::move(u->upload);
      (*diagnostics)[j] = std::move(u->diagnostics);
      return absl::OkStatus();
    });
  }
  absl::StatusOr<PerAgent<align::DiagonalFisher>> Fishers(const std::vector<int>& ids,
                                                          const nn::Vector* actor,
                                                          Dropouts*) override {
    if (actor != nullptr) {
      if (absl::Status s = SetActor(ids, *actor); !s.ok()) return s;
    }
    PerAgent<align::DiagonalFisher> out{.ids = ids};
    for (int i : ids) {
      absl::StatusOr<align::DiagonalFisher> f = agents_[i].FisherContribution();
      if (!f.ok()) return f.status();
      out.values.push_back(*std::move(f));
    }
    return out;
  }
  absl::Status EndInterval(const std::vector<int>& ids, const nn::Vector* actor,
                           Dropouts*) override {
    if (actor != nullptr) {
      if (absl::Status s = SetActor(ids, *actor); !s.ok()) return s;
    }
    for (int i : ids) agents_[i].EndInterval();
    return absl::OkStatus();
  }
  bool MayRejoin(int) override { return true; }
  absl::Status Rejoin(int id, const JoinState& join) override {
    absl::StatusOr<UavAgent> a = UavAgent::Create(id, options_, method_, join.actor);
    if (!a.ok()) return a.status();
    if (a->normalizes_observations()) {
      if (absl::Status s = a->SetObservationStats(join.observations); !s.ok()) return s;
    }
    agents_[id] = *std::move(a);
    return absl::OkStatus();
  }
  std::vector<UavAgent>& agents() { return agents_; }

 private:
  absl::Status SetActor(const std::vector<int>& ids, const nn::Vector& actor) {
    for (int i : ids) {
      if (absl::Status s = agents_[i].SetActor(actor); !s.ok()) return s;
    }
    return absl::OkStatus();
  }

  const RunOptions& options_;
  const MethodSpec& method_;
  std::vector<UavAgent> agents_;
  FanOut pool_;
  nn::Matrix reward_, obs_;   // a UAV's rewards / observations of every copy (scratch)
  std::vector<int> actions_;  // a step's actions
};

class EmbeddedRun::Server final : public ServerPort {
 public:
  explicit Server(GbsServer server) : server_(std::move(server)) {}

  absl::StatusOr<IntervalStats> MergeStats(const PerAgent<IntervalStats>& clients) override {
    return server_.MergeInterval(clients.values);  // in id order
  }
  absl::StatusOr<AdvantageSummary> ComputeAdvantages(const nn::Matrix& states,
                                                     const PerAgent<nn::Matrix>& rewards,
                                                     bool done) override {
    return server_.ComputeAdvantages(states, rewards.ids, rewards.values, done);
  }
  absl::StatusOr<RoundResult> ApplyRound(
      const std::vector<align::ClientUpdate>& uploads,
      const std::vector<LocalDiagnostics>& diagnostics) override {
    return server_.ApplyRound(uploads, diagnostics);
  }
  absl::StatusOr<TaskEndSummary> EndTask(
      const std::string& task, const PerAgent<align::DiagonalFisher>& fishers) override {
    return server_.EndTask(task, fishers.values);  // merged in id order
  }
  absl::StatusOr<std::string> Checkpoint() override { return server_.Save(); }
  absl::StatusOr<JoinState> Join(int) override {
    return JoinState{.actor = server_.actor_params(), .observations = server_.observation_stats()};
  }

  const GbsServer& server() const { return server_; }
  GbsServer& mutable_server() { return server_; }

 private:
  GbsServer server_;
};

EmbeddedRun::EmbeddedRun(const RunOptions& options, const MethodSpec& method)
    : options_(options), method_(method) {}

EmbeddedRun::~EmbeddedRun() = default;

const GbsServer* EmbeddedRun::server() const {
  return server_ != nullptr ? &server_->server() : nullptr;
}

absl::StatusOr<std::unique_ptr<EmbeddedRun>> EmbeddedRun::Create(const RunOptions& options,
                                                                 const MethodSpec& method) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  std::unique_ptr<EmbeddedRun> run(new EmbeddedRun(options, method));
  absl::StatusOr<RolloutEnvs> envs = RolloutEnvs::Create(run->options_, run->method_);
  if (!envs.ok()) return envs.status();
  run->env_ = std::make_unique<Env>(*std::move(envs));
  run->ports_.env = run->env_.get();
  if (UsesAgents(method)) {
    absl::StatusOr<GbsServer> server = GbsServer::Create(ServerOptionsOf(options), method);
    if (!server.ok()) return server.status();
    std::vector<UavAgent> agents;
    for (int i = 0; i < options.env.num_uavs; ++i) {
      absl::StatusOr<UavAgent> a = UavAgent::Create(i, options, method, server->actor_params());
      if (!a.ok()) return a.status();
      agents.push_back(*std::move(a));
    }
    run->server_ = std::make_unique<Server>(*std::move(server));
    run->agents_ = std::make_unique<Agents>(run->options_, run->method_, std::move(agents));
    run->ports_.server = run->server_.get();
    run->ports_.agents = run->agents_.get();
  } else {
    absl::StatusOr<std::unique_ptr<baselines::CentralPlanner>> planner =
        MakePlanner(options, method);
    if (!planner.ok()) return planner.status();
    run->planner_ = *std::move(planner);
    run->ports_.planner = run->planner_.get();
  }
  return run;
}

absl::Status EmbeddedRun::Run(const LoopHooks& hooks, const LoopStart& start) {
  return RunLoop(options_, method_, ports_, hooks, start);
}

absl::StatusOr<std::string> EmbeddedRun::SaveState() const {
  ComponentStates c;
  if (planner_ != nullptr) {
    absl::StatusOr<std::string> p = planner_->SaveState();
    if (!p.ok()) return p.status();
    c.planner = true;
    c.planner_state = *std::move(p);
    return SerializeComponents(c);
  }
  c.server = server_->server().Save();
  for (const UavAgent& a : agents_->agents()) {
    absl::StatusOr<std::string> s = a.SaveState();
    if (!s.ok()) return s.status();
    c.agents.push_back(*std::move(s));
  }
  return SerializeComponents(c);
}

absl::StatusOr<std::string> EmbeddedRun::SaveState(std::optional<ReplayLogPosition>* log,
                                                   ReplayLogUpdate* update) const {
  *update = ReplayLogUpdate();
  const auto* maddpg = dynamic_cast<const baselines::FedMaddpgPlanner*>(planner_.get());
  if (maddpg == nullptr) return SaveState();
  const baselines::MaddpgReplayBuffer& replay = maddpg->maddpg().replay();
  const int64_t added = replay.added(), stored = replay.size();
  const std::optional<ReplayLogPosition>& at = *log;
  const bool continues = at.has_value() && at->end >= added - stored && at->end <= added &&
                         at->records + (added - at->end) < 2 * int64_t{replay.capacity()};
  const ReplayLogPosition next =
      continues ? ReplayLogPosition{.generation = at->generation,
                                    .records = at->records + (added - at->end),
                                    .end = added}
                : ReplayLogPosition{.generation = at.has_value() ? at->generation + 1 : 0,
                                    .records = stored,
                                    .end = added};
  absl::StatusOr<std::string> p = maddpg->SaveLoggedState(next.generation, next.records);
  if (!p.ok()) return p.status();
  if (continues) {
    maddpg->AppendReplayRecords(at->end, &update->bytes);
  } else {
    update->start = true;
    update->bytes = maddpg->ReplayLogHeader(next.generation);
    maddpg->AppendReplayRecords(added - stored, &update->bytes);
  }
  *log = next;
  ComponentStates c;
  c.planner = true;
  c.planner_state = *std::move(p);
  return SerializeComponents(c);
}

absl::Status EmbeddedRun::RestoreState(std::string_view data) {
  const int num_agents = planner_ != nullptr ? 0 : static_cast<int>(agents_->agents().size());
  absl::StatusOr<ComponentStates> c = ParseComponents(data, num_agents);
  if (!c.ok()) return c.status();
  if (planner_ != nullptr) return planner_->RestoreState(c->planner_state);
  if (absl::Status s = server_->mutable_server().Restore(c->server); !s.ok()) return s;
  for (int i = 0; i < num_agents; ++i) {
    // An agent absent when the state was written starts afresh with the GBS's actor (a rejoin).
    absl::Status s = c->agents[i].empty()
                         ? agents_->Rejoin(i, JoinState{.actor = server_->server().actor_params(),
                                                        .observations =
                                                            server_->server().observation_stats()})
                         : agents_->agents()[i].RestoreState(c->agents[i]);
    if (!s.ok()) return absl::Status(s.code(), absl::StrCat("agent ", i, ": ", s.message()));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<EpisodeRow>> RunEmbedded(const RunOptions& options,
                                                    const MethodSpec& method, LoopHooks hooks) {
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> run = EmbeddedRun::Create(options, method);
  if (!run.ok()) return run.status();
  std::vector<EpisodeRow> rows;
  std::function<absl::Status(const EpisodeRow&)> user = hooks.on_episode;
  hooks.on_episode = [&](const EpisodeRow& row) -> absl::Status {
    rows.push_back(row);
    return user ? user(row) : absl::OkStatus();
  };
  if (absl::Status s = (*run)->Run(hooks); !s.ok()) return s;
  return rows;
}

}  // namespace scfl::experiment
