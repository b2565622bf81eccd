#include "core/experiment/embedded.h"

#include <algorithm>
#include <utility>

#include "core/common/fan_out.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/strategy.h"
#include "core/nn/serialize.h"

namespace scfl::experiment {

class EmbeddedRun::Env final : public EnvPort {
 public:
  Env(const RunOptions& options, const MethodSpec& method, env::SwarmEnv env)
      : options_(options), method_(method), env_(std::move(env)) {}

  absl::Status Reset(int episode) override {
    const env::TaskChain& chain = options_.chain;
    if (absl::Status s = StartEpisode(options_, method_, env::EpisodeSeed(options_.seed, episode),
                                      chain.phases[chain.PhaseOf(episode)], env_);
        !s.ok()) {
      return s;
    }
    view_.last = env_.last();
    view_.uav_positions = env_.uav_positions();
    view_.user_positions = env_.users().positions();
    return absl::OkStatus();
  }
  absl::Status Step(int t, const std::vector<int>& actions) override {
    absl::StatusOr<const env::StepResult*> step = env_.Step(actions);
    if (!step.ok()) return step.status();
    view_.last = **step;
    view_.uav_positions = env_.uav_positions();
    return absl::OkStatus();
  }
  const EnvView& view() const override { return view_; }

 private:
  const RunOptions& options_;
  const MethodSpec& method_;
  env::SwarmEnv env_;
  EnvView view_;
};

class EmbeddedRun::Agents final : public AgentsPort {
 public:
  explicit Agents(std::vector<UavAgent> agents)
      : agents_(std::move(agents)),
        pool_(std::max(0, static_cast<int>(agents_.size()) - 1)) {}

  absl::Status Rollout(EnvPort& env, int t, int max_steps,
                       const std::function<absl::Status(const env::StepResult&)>& on_step) override {
    const int n = static_cast<int>(agents_.size());
    actions_.resize(n);
    for (int k = 0; k < max_steps; ++k, ++t) {
      const env::StepResult& before = env.view().last;
      for (int i = 0; i < n; ++i) {
        obs_ = before.observations.col(i).cast<nn::Scalar>();
        absl::StatusOr<std::optional<Action>> a = agents_[i].Step(nullptr, false, &obs_, false);
        if (!a.ok()) return a.status();
        actions_[i] = (*a)->action;
      }
      if (absl::Status s = env.Step(t, actions_); !s.ok()) return s;
      const env::StepResult& r = env.view().last;
      for (int i = 0; i < n; ++i) {
        reward_ = r.rewards.col(i).cast<nn::Scalar>();
        absl::StatusOr<std::optional<Action>> a = agents_[i].Step(&reward_, r.done, nullptr, false);
        if (!a.ok()) return a.status();
      }
      if (absl::Status s = on_step(r); !s.ok()) return s;
      if (r.done) break;
    }
    return absl::OkStatus();
  }
  absl::StatusOr<std::vector<align::RewardStats>> RewardStats() override {
    std::vector<align::RewardStats> out;
    for (const UavAgent& a : agents_) out.push_back(a.LocalRewardStats());
    return out;
  }
  absl::StatusOr<std::vector<nn::Matrix>> Normalise(const align::RewardStats& global) override {
    std::vector<nn::Matrix> out;
    for (const UavAgent& a : agents_) {
      absl::StatusOr<nn::Matrix> z = a.NormalisedRewards(global);
      if (!z.ok()) return z.status();
      out.push_back(*std::move(z));
    }
    return out;
  }
  absl::StatusOr<int> SetAdvantages(const std::vector<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch) override {
    int num_batches = 0;
    for (size_t i = 0; i < agents_.size(); ++i) {
      absl::StatusOr<int> b = agents_[i].SetAdvantages(advantages[i], schedule, minibatch);
      if (!b.ok()) return b.status();
      num_batches = *b;
    }
    return num_batches;
  }
  // The round's gradients, the agents on a small thread pool (each touches only its own state, so
  // the results do not depend on it).
  absl::Status ComputeUpdates(int epoch, int batch, const nn::Vector* actor,
                              std::vector<align::ClientUpdate>* uploads,
                              std::vector<LocalDiagnostics>* diagnostics) override {
    const int n = static_cast<int>(agents_.size());
    uploads->resize(n);
    diagnostics->resize(n);
    return pool_.Run(n, [&](int i) -> absl::Status {
      absl::StatusOr<LearnerUpdate> u = agents_[i].ComputeUpdate(epoch, batch, actor);
      if (!u.ok()) return u.status();
      (*uploads)[i] = std::move(u->upload);
      (*diagnostics)[i] = std::move(u->diagnostics);
      return absl::OkStatus();
    });
  }
  absl::StatusOr<std::vector<align::DiagonalFisher>> Fishers(const nn::Vector* actor) override {
    if (actor != nullptr) {
      if (absl::Status s = SetActor(*actor); !s.ok()) return s;
    }
    std::vector<align::DiagonalFisher> out;
    for (const UavAgent& a : agents_) {
      absl::StatusOr<align::DiagonalFisher> f = a.FisherContribution();
      if (!f.ok()) return f.status();
      out.push_back(*std::move(f));
    }
    return out;
  }
  std::vector<UavAgent>& agents() { return agents_; }
  absl::Status EndInterval(const nn::Vector* actor) override {
    if (actor != nullptr) {
      if (absl::Status s = SetActor(*actor); !s.ok()) return s;
    }
    for (UavAgent& a : agents_) a.EndInterval();
    return absl::OkStatus();
  }

 private:
  absl::Status SetActor(const nn::Vector& actor) {
    for (UavAgent& a : agents_) {
      if (absl::Status s = a.SetActor(actor); !s.ok()) return s;
    }
    return absl::OkStatus();
  }

  std::vector<UavAgent> agents_;
  FanOut pool_;
  nn::Vector reward_, obs_;   // column scratch
  std::vector<int> actions_;  // a step's actions
};

class EmbeddedRun::Server final : public ServerPort {
 public:
  explicit Server(GbsServer server) : server_(std::move(server)) {}

  absl::StatusOr<align::RewardStats> MergeStats(
      const std::vector<align::RewardStats>& clients) override {
    return server_.MergeStats(clients);
  }
  absl::StatusOr<AdvantageSummary> ComputeAdvantages(const nn::Matrix& states,
                                                     const std::vector<nn::Matrix>& rewards,
                                                     bool done) override {
    return server_.ComputeAdvantages(states, rewards, done);
  }
  absl::StatusOr<RoundResult> ApplyRound(
      const std::vector<align::ClientUpdate>& uploads,
      const std::vector<LocalDiagnostics>& diagnostics) override {
    return server_.ApplyRound(uploads, diagnostics);
  }
  absl::StatusOr<TaskEndSummary> EndTask(
      const std::string& task, const std::vector<align::DiagonalFisher>& fishers) override {
    return server_.EndTask(task, fishers);
  }
  absl::StatusOr<std::string> Checkpoint() override { return server_.Save(); }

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
  absl::StatusOr<env::SwarmEnv> env = env::SwarmEnv::Create(options.env);
  if (!env.ok()) return env.status();
  std::unique_ptr<EmbeddedRun> run(new EmbeddedRun(options, method));
  run->env_ = std::make_unique<Env>(run->options_, run->method_, std::move(*env));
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
    run->agents_ = std::make_unique<Agents>(std::move(agents));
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

namespace {
constexpr std::string_view kRunStateTag = "scfl.experiment.EmbeddedRun.state.v1";
}  // namespace

absl::StatusOr<std::string> EmbeddedRun::SaveState() const {
  std::string out;
  nn::AppendString(&out, kRunStateTag);
  if (planner_ != nullptr) {
    absl::StatusOr<std::string> p = planner_->SaveState();
    if (!p.ok()) return p.status();
    nn::AppendInt(&out, 0);
    nn::AppendString(&out, *p);
    return out;
  }
  nn::AppendInt(&out, static_cast<int64_t>(agents_->agents().size()));
  nn::AppendString(&out, server_->server().Save());
  for (const UavAgent& a : agents_->agents()) {
    absl::StatusOr<std::string> s = a.SaveState();
    if (!s.ok()) return s.status();
    nn::AppendString(&out, *s);
  }
  return out;
}

absl::Status EmbeddedRun::RestoreState(std::string_view data) {
  std::string_view in = data;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return tag.status();
  if (*tag != kRunStateTag) {
    return absl::InvalidArgumentError(absl::StrCat("run state: a \"", *tag,
                                                   "\" record, expected \"", std::string(kRunStateTag), "\""));
  }
  absl::StatusOr<int64_t> num_agents = nn::ReadInt(&in);
  if (!num_agents.ok()) return num_agents.status();
  const int64_t expected = planner_ != nullptr ? 0 : static_cast<int64_t>(agents_->agents().size());
  if (*num_agents != expected) {
    return absl::InvalidArgumentError(absl::StrCat("run state: ", *num_agents,
                                                   " agents, this run has ", expected));
  }
  if (planner_ != nullptr) {
    absl::StatusOr<std::string> p = nn::ReadString(&in);
    if (!p.ok()) return p.status();
    if (!in.empty()) return absl::InvalidArgumentError("run state: trailing bytes");
    return planner_->RestoreState(*p);
  }
  absl::StatusOr<std::string> server = nn::ReadString(&in);
  if (!server.ok()) return server.status();
  std::vector<std::string> agents;
  for (int64_t i = 0; i < *num_agents; ++i) {
    absl::StatusOr<std::string> a = nn::ReadString(&in);
    if (!a.ok()) return a.status();
    agents.push_back(*std::move(a));
  }
  if (!in.empty()) return absl::InvalidArgumentError("run state: trailing bytes");
  if (absl::Status s = server_->mutable_server().Restore(*server); !s.ok()) return s;
  for (size_t i = 0; i < agents.size(); ++i) {
    if (absl::Status s = agents_->agents()[i].RestoreState(agents[i]); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("agent ", i, ": ", s.message()));
    }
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
