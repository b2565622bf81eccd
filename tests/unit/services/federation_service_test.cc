// The FederationService class (with N LearnerServices and a core SwarmEnv) and its gRPC adapter:
// the training loop run through the service classes (the gRPC binding of its ports over the
// in-process services) gives the embedded run's GBS state and episode rows bit for bit (scfl,
// fed_mappo_ewc); CentralAct reproduces the embedded Fed-MADDPG and K-means episodes and the
// direct FedMaddpg / placement calls; every bad request is
// InvalidArgument naming the field with the checkpoint unchanged; out-of-order calls are
// FailedPrecondition; Checkpoint / Restore round-trips; the adapter serves over loopback.
#include "services/federation/federation_service.h"

#include <cmath>
#include <functional>
#include <optional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "core/baselines/placement.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "core/experiment/embedded.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/loop.h"
#include "core/experiment/resume.h"
#include "core/experiment/roster.h"
#include "core/experiment/run_options.h"
#include "core/experiment/strategy.h"
#include "core/rl/schedules.h"
#include "grpcpp/grpcpp.h"
#include "services/common/convert.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/env/env_service.h"
#include "services/learner/learner_service.h"
#include "services/platform/remote_ports.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;
namespace v1 = ::scfl::v1;

// Two UAVs, two one-episode phases of 20 steps, intervals of 10: two aggregations per episode and
// 2 epochs of 2 minibatches (8 + 2 samples) each; small networks.
std::string TinyYaml(const std::string& method, int seed = 3) {
  return absl::StrCat("run: {method: ", method, ", seed: ", seed, "}\n", R"(env:
  num_uavs: 2
  initial_xy: [[600, 700], [1400, 1300]]
  horizon: 20
chain:
  - {preset: urban, episodes: 1, users: {num_users: 10}}
  - {preset: rural, episodes: 1, users: {num_users: 12}}
training:
  interval: 10
  epochs: 2
  minibatch: 8
  actor_hidden: [16, 16]
  critic_hidden: [16, 16]
  critic_epochs: 2
  critic_minibatch: 8
maddpg:
  actor_hidden: [16, 16]
  critic_hidden: [16, 16]
  batch_size: 8
  warmup: 8
  replay_capacity: 100
)");
}

// The config of a test that builds the interval requests by hand: without observation
// normalisation (on by default), whose statistics such requests would have to carry too; the
// services' handling of them is NonDefaultLearningChoicesThroughTheServicesEqualTheEmbeddedRun's.
std::string HandDriven(const std::string& yaml) {
  return absl::StrReplaceAll(yaml, {{"training:\n", "training:\n  normalize_observations: false\n"}});
}

experiment::RunConfig ConfigOf(const std::string& yaml) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

// The embedded run's episode rows and, for G-MAPPO, its GBS state after the chain.
struct EmbeddedResult {
  std::vector<experiment::EpisodeRow> rows;
  std::string server_state;
};

EmbeddedResult RunEmbedded(const std::string& yaml) {
  const experiment::RunConfig c = ConfigOf(yaml);
  absl::StatusOr<std::unique_ptr<experiment::EmbeddedRun>> run =
      experiment::EmbeddedRun::Create(c.run, *experiment::FindMethod(c.method));
  EXPECT_TRUE(run.ok()) << run.status();
  EmbeddedResult r;
  experiment::LoopHooks hooks;
  hooks.on_episode = [&](const experiment::EpisodeRow& row) {
    r.rows.push_back(row);
    return absl::OkStatus();
  };
  const absl::Status s = (*run)->Run(hooks);
  EXPECT_TRUE(s.ok()) << s;
  if ((*run)->server() != nullptr) r.server_state = (*run)->server()->Save();
  return r;
}

#define ASSERT_OK(expr)                          \
  do {                                           \
    const absl::Status _s = (expr);              \
    ASSERT_TRUE(_s.ok()) << #expr << ": " << _s; \
  } while (0)

template <typename M>
void Column(const M& m, int i, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  for (Eigen::Index r = 0; r < m.rows(); ++r) out->Add(static_cast<double>(m(r, i)));
}

// The env port with the actions of every step recorded.
class RecordingEnv final : public experiment::EnvPort {
 public:
  explicit RecordingEnv(experiment::EnvPort* env) : env_(env) {}
  absl::Status Reset(int episode) override { return env_->Reset(episode); }
  absl::Status Step(int t, const std::vector<int>& actions) override {
    actions_.push_back(actions);
    return env_->Step(t, actions);
  }
  int copies() const override { return env_->copies(); }
  const experiment::EnvView& view(int copy) const override { return env_->view(copy); }
  const std::vector<std::vector<int>>& actions() const { return actions_; }

 private:
  experiment::EnvPort* env_;
  std::vector<std::vector<int>> actions_;
};

// An EnvApi that forwards to an in-process EnvService (what a learner's env connection is here).
class ForwardingEnv final : public EnvApi {
 public:
  explicit ForwardingEnv(EnvApi* env) : env_(env) {}
  absl::Status Configure(const v1::ConfigureEnvRequest& r, v1::ConfigureEnvResponse* o) override {
    return env_->Configure(r, o);
  }
  absl::Status Reset(const v1::ResetRequest& r, v1::ResetResponse* o) override {
    return env_->Reset(r, o);
  }
  absl::Status Step(const v1::StepRequest& r, v1::StepResponse* o) override {
    return env_->Step(r, o);
  }
  absl::Status SetAbsent(const v1::SetAbsentRequest& r, v1::SetAbsentResponse* o) override {
    return env_->SetAbsent(r, o);
  }
  absl::Status GetState(const v1::GetStateRequest& r, v1::GetStateResponse* o) override {
    return env_->GetState(r, o);
  }
  absl::Status GetSteps(const v1::GetStepsRequest& r, v1::GetStepsResponse* o) override {
    return env_->GetSteps(r, o);
  }
  absl::Status EvaluateDeployment(const v1::EvaluateDeploymentRequest& r,
                                  v1::EvaluateDeploymentResponse* o) override {
    return env_->EvaluateDeployment(r, o);
  }

 private:
  EnvApi* env_;
};

// A learner process that dies (every call UNAVAILABLE, as over a closed socket) at its
// `kill_at`-th call of `rpc`, and comes back as a fresh process (a new LearnerService) once the
// driver has asked `away` times whether it is reachable (ServiceSet::learner_ready).
class MortalLearner final : public LearnerApi {
 public:
  using Make = std::function<std::unique_ptr<LearnerService>()>;
  MortalLearner(Make make, std::string rpc, int kill_at, int away)
      : make_(std::move(make)), inner_(make_()), rpc_(std::move(rpc)), kill_at_(kill_at),
        away_(away) {}

  bool Ready() { return !dead_ || ++asked_ >= away_; }
  bool dead() const { return dead_; }
  int deaths() const { return deaths_; }
  LearnerService& inner() { return *inner_; }

  absl::Status Configure(const v1::ConfigureLearnerRequest& r, v1::ConfigureLearnerResponse* o) override {
    if (dead_ && asked_ >= away_) {  // restarted: a new process, nothing of the old one
      inner_ = make_();
      dead_ = false;
    }
    return Call("Configure", [&] { return inner_->Configure(r, o); });
  }
  absl::Status Act(const v1::ActRequest& r, v1::ActResponse* o) override {
    return Call("Act", [&] { return inner_->Act(r, o); });
  }
  absl::Status RunSteps(const v1::RunStepsRequest& r, v1::RunStepsResponse* o) override {
    return Call("RunSteps", [&] { return inner_->RunSteps(r, o); });
  }
  absl::Status GetRewardStats(const v1::GetRewardStatsRequest& r,
                              v1::GetRewardStatsResponse* o) override {
    return Call("GetRewardStats", [&] { return inner_->GetRewardStats(r, o); });
  }
  absl::Status NormaliseRewards(const v1::NormaliseRewardsRequest& r,
                                v1::NormaliseRewardsResponse* o) override {
    return Call("NormaliseRewards", [&] { return inner_->NormaliseRewards(r, o); });
  }
  absl::Status SetAdvantages(const v1::SetAdvantagesRequest& r,
                             v1::SetAdvantagesResponse* o) override {
    return Call("SetAdvantages", [&] { return inner_->SetAdvantages(r, o); });
  }
  absl::Status ComputeUpdate(const v1::ComputeUpdateRequest& r,
                             v1::ComputeUpdateResponse* o) override {
    return Call("ComputeUpdate", [&] { return inner_->ComputeUpdate(r, o); });
  }
  absl::Status SetActor(const v1::SetActorRequest& r, v1::SetActorResponse* o) override {
    return Call("SetActor", [&] { return inner_->SetActor(r, o); });
  }
  absl::Status GetFisher(const v1::GetFisherRequest& r, v1::GetFisherResponse* o) override {
    return Call("GetFisher", [&] { return inner_->GetFisher(r, o); });
  }
  absl::Status EndInterval(const v1::EndIntervalRequest& r, v1::EndIntervalResponse* o) override {
    return Call("EndInterval", [&] { return inner_->EndInterval(r, o); });
  }
  absl::Status GetStatus(const v1::GetLearnerStatusRequest& r, v1::LearnerStatus* o) override {
    return Call("GetStatus", [&] { return inner_->GetStatus(r, o); });
  }
  absl::Status SaveState(const v1::SaveLearnerStateRequest& r, v1::LearnerState* o) override {
    return Call("SaveState", [&] { return inner_->SaveState(r, o); });
  }
  absl::Status RestoreState(const v1::LearnerState& r,
                            v1::RestoreLearnerStateResponse* o) override {
    return Call("RestoreState", [&] { return inner_->RestoreState(r, o); });
  }

 private:
  absl::Status Call(const std::string& rpc, const std::function<absl::Status()>& fn) {
    if (!dead_ && rpc == rpc_ && ++calls_ == kill_at_) {
      dead_ = true;
      asked_ = 0;
      ++deaths_;
    }
    if (dead_) return absl::UnavailableError(absl::StrCat("learner: ", rpc, ": Socket closed"));
    return fn();
  }

  Make make_;
  std::unique_ptr<LearnerService> inner_;
  std::string rpc_;
  int kill_at_, away_;
  int calls_ = 0, asked_ = 0, deaths_ = 0;
  bool dead_ = false;
};

// A run through the service classes in this process: an EnvService, the FederationService and N
// LearnerServices behind the gRPC binding of the loop's ports (RemotePorts), so that every call
// of the loop goes through the services' validation and conversions. Learner `mortal` (when set
// before Setup) is a MortalLearner.
class ServicesRun {
 public:
  explicit ServicesRun(const std::string& yaml) : yaml_(yaml), config_(ConfigOf(yaml)) {}

  struct Mortal {
    int id = 1;
    std::string rpc;
    int kill_at = 1;
    int away = 1;
  };
  void SetMortal(const Mortal& m) { mortal_spec_ = m; }
  MortalLearner* mortal() { return mortal_.get(); }

  // Configures every service (RemotePorts::Configure: env, federation, Join + learners).
  void Setup() {
    const bool agents = experiment::UsesAgents(*experiment::FindMethod(config_.method));
    ServiceSet set{.env = &env_, .federation = &fed_, .env_address = "in-process"};
    auto make = [this] {
      return std::make_unique<LearnerService>(
          nullptr, [this](const std::string&) -> absl::StatusOr<std::unique_ptr<EnvApi>> {
            return std::make_unique<ForwardingEnv>(&env_);
          });
    };
    for (int i = 0; agents && i < config_.run.env.num_uavs; ++i) {
      learners_.push_back(make());
      if (mortal_spec_.has_value() && mortal_spec_->id == i) {
        mortal_ = std::make_unique<MortalLearner>(make, mortal_spec_->rpc, mortal_spec_->kill_at,
                                                  mortal_spec_->away);
        set.learners.push_back(mortal_.get());
      } else {
        set.learners.push_back(learners_.back().get());
      }
    }
    if (mortal_ != nullptr) {
      set.learner_ready = [this](int i) { return i != mortal_spec_->id || mortal_->Ready(); };
    }
    absl::StatusOr<std::unique_ptr<RemotePorts>> ports =
        RemotePorts::Configure(config_, yaml_, set);
    ASSERT_TRUE(ports.ok()) << ports.status();
    ports_ = *std::move(ports);
  }

  // Runs the whole chain through the loop.
  void Run() { ASSERT_OK(RunFrom({})); }

  // Runs the loop from `start`; `after_episode` (optional) runs after every episode's row.
  absl::Status RunFrom(const experiment::LoopStart& start,
                       const std::function<absl::Status(const experiment::EpisodeRow&)>&
                           after_episode = nullptr) {
    experiment::LoopPorts ports = ports_->ports();
    RecordingEnv env(ports.env);
    ports.env = &env;
    experiment::LoopHooks hooks;
    hooks.on_episode = [&](const experiment::EpisodeRow& row) {
      rows_.push_back(row);
      return after_episode ? after_episode(row) : absl::OkStatus();
    };
    hooks.on_round = [&](int, const std::string&, const experiment::RoundSummary& r) {
      round_clients_.push_back(r.client_ids);
      return absl::OkStatus();
    };
    hooks.on_membership = [&](const experiment::MembershipEvent& e) { events_.push_back(e); };
    hooks.on_task_end = [&](const std::string&, const experiment::TaskEndSummary* end,
                            const std::string&) {
      if (end != nullptr) end_tasks_.push_back(*end);
      return absl::OkStatus();
    };
    const experiment::MethodSpec method = *experiment::FindMethod(config_.method);
    const absl::Status s = experiment::RunLoop(config_.run, method, ports, hooks, start);
    actions_ = env.actions();
    return s;
  }

  // The federation's state (also while an interval is open, when the Checkpoint RPC refuses).
  std::string Checkpoint() {
    if (std::string gbs = fed_.GbsStateForTesting(); !gbs.empty()) return gbs;
    v1::CheckpointResponse c;
    EXPECT_TRUE(fed_.Checkpoint({}, &c).ok());
    return c.state();
  }

  v1::FederationStatus Status() {
    v1::FederationStatus status;
    EXPECT_TRUE(fed_.GetStatus({}, &status).ok());
    return status;
  }

  FederationService& fed() { return fed_; }
  EnvService& env() { return env_; }
  LearnerService& learner(int i) { return *learners_[i]; }
  RemotePorts& ports() { return *ports_; }
  const std::vector<experiment::EpisodeRow>& rows() const { return rows_; }
  const std::vector<experiment::TaskEndSummary>& end_tasks() const { return end_tasks_; }
  const std::vector<std::vector<int>>& actions() const { return actions_; }
  const std::vector<std::vector<int>>& round_clients() const { return round_clients_; }
  const std::vector<experiment::MembershipEvent>& events() const { return events_; }

 private:
  std::string yaml_;
  experiment::RunConfig config_;
  EnvService env_{nullptr, absl::Seconds(10)};
  FederationService fed_{nullptr};
  std::vector<std::unique_ptr<LearnerService>> learners_;
  std::optional<Mortal> mortal_spec_;
  std::unique_ptr<MortalLearner> mortal_;
  std::unique_ptr<RemotePorts> ports_;
  std::vector<experiment::EpisodeRow> rows_;
  std::vector<experiment::TaskEndSummary> end_tasks_;
  std::vector<std::vector<int>> actions_;
  std::vector<std::vector<int>> round_clients_;
  std::vector<experiment::MembershipEvent> events_;
};

TEST(FederationServiceTest, MappoChainThroughTheServicesEqualsTheEmbeddedRunBitForBit) {
  for (const char* method : {"scfl", "fed_mappo_ewc"}) {
    SCOPED_TRACE(method);
    const std::string yaml = TinyYaml(method);
    const EmbeddedResult expected = RunEmbedded(yaml);
    ServicesRun h(yaml);
    h.Setup();
    h.Run();
    ASSERT_FALSE(testing::Test::HasFatalFailure());
    const std::vector<experiment::EpisodeRow>& got = h.rows();
    ASSERT_EQ(got.size(), expected.rows.size());
    for (size_t e = 0; e < got.size(); ++e) {
      EXPECT_EQ(experiment::EpisodeCsvLine(got[e]), experiment::EpisodeCsvLine(expected.rows[e]))
          << "episode " << e;
      EXPECT_EQ(got[e].rounds, 8);  // 2 intervals x 2 epochs x 2 minibatches
    }
    // The whole GBS: actor, critic, both Adam states, statistics, anchors, EWC, counters.
    EXPECT_TRUE(h.Checkpoint() == expected.server_state);
    ASSERT_EQ(h.end_tasks().size(), 2u);
    const bool ewc = std::string(method) == "fed_mappo_ewc";
    EXPECT_EQ(h.end_tasks()[1].anchor_stored, !ewc);
    EXPECT_EQ(h.end_tasks()[1].num_anchors, ewc ? 0 : 2);
    EXPECT_EQ(h.end_tasks()[1].ewc_tasks, ewc ? 2 : 0);
    EXPECT_EQ(h.end_tasks()[1].fisher_samples, ewc ? 2 * 10 : 0);  // 2 UAVs x the last interval
    v1::FederationStatus status;
    ASSERT_OK(h.fed().GetStatus({}, &status));
    EXPECT_TRUE(status.configured());
    EXPECT_EQ(status.method(), method);
    EXPECT_EQ(status.rounds(), 16);
  }
}

// The learning choices (training.normalize_advantages, gdpo_memory, schedule_horizon, the floors)
// are read by the services from the config exactly as by the embedded run: a non-default
// combination still gives its rows and GBS state bit for bit, and differs from the defaults.
TEST(FederationServiceTest, NonDefaultLearningChoicesThroughTheServicesEqualTheEmbeddedRun) {
  const std::string choices[] = {
      "training:\n  normalize_advantages: false\n  gdpo_memory: per_task\n"
      "  schedule_horizon: task\n  clip_floor: 0.05\n  entropy_floor: 0.049\n",
      "training:\n  gdpo_memory: ema\n  gdpo_ema_decay: 0.6\n  schedule_horizon: task\n",
      // The standard recipe's details: observation statistics travel learner -> federation ->
      // learner every interval; ValueNorm and the clips live in the GBS.
      "training:\n  normalize_observations: true\n  obs_clip: 5\n  normalize_values: true\n"
      "  actor_max_grad_norm: 0.05\n  critic_max_grad_norm: 0.5\n  clip_floor: 0.2\n",
  };
  const EmbeddedResult defaults = RunEmbedded(TinyYaml("scfl"));
  for (const std::string& choice : choices) {
    SCOPED_TRACE(choice);
    const std::string yaml = absl::StrReplaceAll(TinyYaml("scfl"), {{"training:\n", choice}});
    const EmbeddedResult expected = RunEmbedded(yaml);
    ServicesRun h(yaml);
    h.Setup();
    h.Run();
    ASSERT_FALSE(testing::Test::HasFatalFailure());
    const std::vector<experiment::EpisodeRow>& got = h.rows();
    ASSERT_EQ(got.size(), expected.rows.size());
    for (size_t e = 0; e < got.size(); ++e) {
      EXPECT_EQ(experiment::EpisodeCsvLine(got[e]), experiment::EpisodeCsvLine(expected.rows[e]))
          << "episode " << e;
    }
    EXPECT_TRUE(h.Checkpoint() == expected.server_state);
    // The choices changed learning (on this tiny chain the sampled actions, and so the rewards,
    // barely react to a few rounds at lr 1e-4; the GBS state does).
    EXPECT_FALSE(expected.server_state == defaults.server_state);
  }
}

TEST(FederationServiceTest, InitialGlobalActorIsWhatJoinReturns) {
  const std::string yaml = TinyYaml("scfl");
  FederationService fed(nullptr);
  v1::ConfigureFederationRequest r;
  r.mutable_config()->set_yaml(yaml);
  v1::ConfigureFederationResponse resp;
  ASSERT_OK(fed.Configure(r, &resp));
  EXPECT_EQ(resp.method(), "scfl");
  EXPECT_EQ(resp.num_agents(), 2);
  v1::JoinRequest join;
  join.set_uav_id(1);
  v1::JoinResponse joined;
  ASSERT_OK(fed.Join(join, &joined));
  EXPECT_EQ(joined.round(), 0);
  absl::StatusOr<nn::Vector> actor = InitialGlobalActor(ConfigOf(yaml));
  ASSERT_TRUE(actor.ok()) << actor.status();
  ASSERT_EQ(joined.actor_params_size(), actor->size());
  EXPECT_EQ(resp.num_params(), actor->size());
  for (int j = 0; j < joined.actor_params_size(); ++j) ASSERT_EQ(joined.actor_params(j), (*actor)[j]);
  EXPECT_EQ(InitialGlobalActor(ConfigOf(TinyYaml("fed_maddpg"))).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

// --- Quorum and rejoin through the services ------------------------------------------------------

// TinyYaml with three UAVs and federation.quorum `quorum`, two episodes per phase.
std::string ThreeUavYaml(const std::string& method, int quorum) {
  return absl::StrReplaceAll(
      TinyYaml(method),
      {{"  num_uavs: 2\n  initial_xy: [[600, 700], [1400, 1300]]\n",
        "  num_uavs: 3\n  initial_xy: [[600, 700], [1400, 1300], [1000, 400]]\n"},
       {"episodes: 1", "episodes: 2"},
       {"maddpg:\n", absl::StrCat("federation: {quorum: ", quorum, "}\nmaddpg:\n")}});
}

// training.rollout_envs = 2 (MAPPO's parallel rollouts): the env service steps two env copies,
// every learner's one Step call carries its UAV's action in both and stores both transitions;
// the rows, and the whole GBS, are the embedded run's bit for bit.
TEST(FederationServiceTest, RolloutEnvsThroughTheServicesEqualTheEmbeddedRunBitForBit) {
  for (const char* method : {"scfl", "fed_mappo_ewc"}) {
    SCOPED_TRACE(method);
    const std::string yaml = absl::StrReplaceAll(
        ThreeUavYaml(method, 3),
        {{"training:\n", "training:\n  rollout_envs: 2\n"},
         {"maddpg:\n", "checkpoint: {every_episodes: 2}\nmaddpg:\n"}});
    const EmbeddedResult expected = RunEmbedded(yaml);
    const EmbeddedResult one_env = RunEmbedded(ThreeUavYaml(method, 3));
    ServicesRun h(yaml);
    h.Setup();
    h.Run();
    ASSERT_FALSE(testing::Test::HasFatalFailure());
    const std::vector<experiment::EpisodeRow>& got = h.rows();
    ASSERT_EQ(got.size(), 4u);
    ASSERT_EQ(expected.rows.size(), 4u);
    for (size_t e = 0; e < got.size(); ++e) {
      EXPECT_EQ(experiment::EpisodeCsvLine(got[e]), experiment::EpisodeCsvLine(expected.rows[e]))
          << "episode " << e;
      // A group's 2 intervals x 2 epochs x ceil(2 copies x 10 / 8) minibatches, on its first row.
      EXPECT_EQ(got[e].rounds, e % 2 == 0 ? 12 : 0);
    }
    EXPECT_TRUE(h.Checkpoint() == expected.server_state);
    EXPECT_FALSE(expected.server_state == one_env.server_state);
    // One Step call per lockstep step and learner: 2 groups x 20 steps.
    EXPECT_EQ(h.actions().size(), 0u);  // the driver never steps the env itself
    EXPECT_EQ(h.Status().rounds(), 24);
  }
}

// The gRPC binding with a learner that dies mid-rollout (the env is told at once and its UAV
// hovers; the learner still stepping goes on), is left out of the interval's merges and rounds,
// and, restarted, rejoins as a fresh agent with the current actor.
TEST(FederationServiceTest, ALearnerThatDiesIsLeftOutAndRejoinsThroughTheServices) {
  for (const char* rpc : {"RunSteps", "ComputeUpdate", "GetRewardStats"}) {
    SCOPED_TRACE(rpc);
    ServicesRun h(ThreeUavYaml("scfl", 2));
    h.SetMortal({.id = 1, .rpc = rpc, .kill_at = 2, .away = 2});
    h.Setup();
    ASSERT_FALSE(testing::Test::HasFatalFailure());
    ASSERT_OK(h.RunFrom({}));
    EXPECT_EQ(h.rows().size(), 4u);
    ASSERT_EQ(h.round_clients().size(), 32u);  // 8 intervals x 4 rounds
    const std::vector<int> all = {0, 1, 2}, without = {0, 2};
    int first_without = -1, last_without = -1;
    for (int k = 0; k < 32; ++k) {
      if (h.round_clients()[k] == without) {
        if (first_without < 0) first_without = k;
        last_without = k;
      } else {
        EXPECT_EQ(h.round_clients()[k], all) << "round " << k;
      }
    }
    ASSERT_GE(first_without, 0);
    EXPECT_LT(last_without, 31);  // back before the end
    for (int k = first_without; k <= last_without; ++k) EXPECT_EQ(h.round_clients()[k], without);
    ASSERT_EQ(h.events().size(), 2u);
    EXPECT_FALSE(h.events()[0].joined);
    EXPECT_EQ(h.events()[0].id, 1);
    EXPECT_THAT(std::string(h.events()[0].why.message()), HasSubstr("Socket closed"));
    EXPECT_TRUE(h.events()[1].joined);
    EXPECT_EQ(h.mortal()->deaths(), 1);
    EXPECT_FALSE(h.mortal()->dead());
    // The restarted learner is a fresh agent: it has acted only since it rejoined.
    v1::LearnerStatus back, steady;
    ASSERT_OK(h.mortal()->GetStatus({}, &back));
    ASSERT_OK(h.learner(0).GetStatus({}, &steady));
    EXPECT_TRUE(back.configured());
    EXPECT_EQ(steady.actions(), 80);
    EXPECT_LT(back.actions(), steady.actions());
    EXPECT_GT(back.actions(), 0);
    // The federation saw the rounds without UAV 1.
    EXPECT_EQ(h.Status().rounds(), 32);
  }
}

// With the default quorum (every learner), the first drop-out stops the loop with QuorumLost.
TEST(FederationServiceTest, BelowTheQuorumTheServicesRunStops) {
  ServicesRun h(ThreeUavYaml("fed_mappo_ewc", 3));
  h.SetMortal({.id = 1, .rpc = "SetAdvantages", .kill_at = 3, .away = 1});
  h.Setup();
  ASSERT_FALSE(testing::Test::HasFatalFailure());
  const absl::Status s = h.RunFrom({});
  EXPECT_TRUE(experiment::IsQuorumLost(s)) << s;
  EXPECT_THAT(std::string(s.message()),
              HasSubstr("quorum lost in set advantages of episode 1: 2 of 3 learners present, the "
                        "quorum is 3"));
  EXPECT_EQ(h.rows().size(), 1u);
}

// Resume through the services (the distributed --resume): a run saved after episode 1
// (RemotePorts::SaveState) and restored into fresh services (RestoreState) continues exactly as
// the uninterrupted run: the same rows, rounds and final GBS, the round ids going on. A state
// saved with a learner absent restores it afresh. The format is the embedded run's.
TEST(FederationServiceTest, ServicesRestoredFromAResumeStateContinueAsTheUninterruptedRun) {
  for (const char* method :
       {"scfl", "fed_mappo_ewc", "fed_maddpg", "static_kmeans", "scfl/rollout_envs=2"}) {
    SCOPED_TRACE(method);
    // The last: two env copies, the state written after the first group (episodes 0 and 1).
    const bool copies = std::string(method) == "scfl/rollout_envs=2";
    if (copies) method = "scfl";
    const std::string yaml =
        copies ? absl::StrReplaceAll(ThreeUavYaml(method, 3),
                                     {{"training:\n", "training:\n  rollout_envs: 2\n"},
                                      {"maddpg:\n", "checkpoint: {every_episodes: 2}\nmaddpg:\n"}})
               : ThreeUavYaml(method, 3);
    ServicesRun whole(yaml);
    whole.Setup();
    ASSERT_OK(whole.RunFrom({}));
    std::string saved;
    int64_t steps = 0;
    ServicesRun first(yaml);
    first.Setup();
    const absl::Status stopped = first.RunFrom({}, [&](const experiment::EpisodeRow& row) {
      steps += 20;
      if (row.episode != 1) return absl::OkStatus();
      absl::StatusOr<std::string> state = first.ports().SaveState({true, true, true});
      if (!state.ok()) return state.status();
      saved = *state;
      return absl::CancelledError("stop after episode 1");
    });
    ASSERT_EQ(stopped.code(), absl::StatusCode::kCancelled) << stopped;
    // The embedded run's state after the same episode has the same bytes.
    const experiment::RunConfig c = ConfigOf(yaml);
    auto embedded = experiment::EmbeddedRun::Create(c.run, *experiment::FindMethod(method));
    ASSERT_TRUE(embedded.ok());
    std::string embedded_state;
    experiment::LoopHooks hooks;
    hooks.on_episode = [&](const experiment::EpisodeRow& row) -> absl::Status {
      if (row.episode != 1) return absl::OkStatus();
      absl::StatusOr<std::string> state = (*embedded)->SaveState();
      if (!state.ok()) return state.status();
      embedded_state = *state;
      return absl::CancelledError("stop");
    };
    EXPECT_EQ((*embedded)->Run(hooks).code(), absl::StatusCode::kCancelled);
    EXPECT_TRUE(saved == embedded_state);

    ServicesRun resumed(yaml);
    resumed.Setup();
    ASSERT_OK(resumed.ports().RestoreState(saved));
    ASSERT_OK(resumed.RunFrom({.first_episode = 2, .steps_done = steps}));
    ASSERT_EQ(resumed.rows().size(), 2u);
    for (int e = 0; e < 2; ++e) {
      EXPECT_EQ(experiment::EpisodeCsvLine(resumed.rows()[e]),
                experiment::EpisodeCsvLine(whole.rows()[e + 2]));
    }
    if (experiment::UsesAgents(*experiment::FindMethod(method))) {
      EXPECT_TRUE(resumed.Checkpoint() == whole.Checkpoint());
      EXPECT_EQ(resumed.Status().rounds(), whole.Status().rounds());
      // Saved with learner 2 absent: it comes back afresh; the rest restores.
      absl::StatusOr<std::string> partial = resumed.ports().SaveState({true, true, false});
      ASSERT_TRUE(partial.ok()) << partial.status();
      absl::StatusOr<experiment::ComponentStates> parsed =
          experiment::ParseComponents(*partial, 3);
      ASSERT_TRUE(parsed.ok());
      EXPECT_TRUE(parsed->agents[2].empty());
      ServicesRun again(yaml);
      again.Setup();
      ASSERT_OK(again.ports().RestoreState(*partial));
      v1::LearnerStatus fresh;
      ASSERT_OK(again.learner(2).GetStatus({}, &fresh));
      EXPECT_EQ(fresh.actions(), 0);
    }
    // Bytes of another run are refused.
    ServicesRun other(ThreeUavYaml(std::string(method) == "scfl" ? "fed_mappo" : "scfl", 3));
    other.Setup();
    EXPECT_FALSE(other.ports().RestoreState(saved).ok());
    EXPECT_EQ(other.ports().RestoreState("garbage").code(), absl::StatusCode::kInvalidArgument);
  }
}

// The federation's side of the quorum: interval calls over at least federation.quorum UAVs
// (fewer is refused naming "clients", nothing applied), Join reporting the global statistics.
TEST(FederationServiceTest, IntervalCallsTakeAtLeastTheQuorumAndJoinGivesTheStatistics) {
  FederationService fed(nullptr);
  v1::ConfigureFederationRequest configure;
  configure.mutable_config()->set_yaml(HandDriven(ThreeUavYaml("scfl", 2)));
  v1::ConfigureFederationResponse configured;
  ASSERT_OK(fed.Configure(configure, &configured));
  auto stats = [](int uav, double mean) {
    v1::ClientRewardStats c;
    c.set_uav_id(uav);
    c.mutable_stats()->set_count(4);
    for (int k = 0; k < env::kNumObjectives; ++k) {
      c.mutable_stats()->add_mean(mean + k);
      c.mutable_stats()->add_m2(1.0);
    }
    return c;
  };
  const std::string before = fed.GbsStateForTesting();
  v1::MergeRewardStatsRequest one;
  one.set_interval(0);
  *one.add_clients() = stats(2, 1.0);
  v1::MergeRewardStatsResponse merged;
  const absl::Status refused = fed.MergeRewardStats(one, &merged);
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(refused.message(),
            "clients: UAV 0 is missing (2 of the 3 UAVs are required, federation.quorum; got 1)");
  EXPECT_TRUE(fed.GbsStateForTesting() == before);
  v1::MergeRewardStatsRequest two = one;
  *two.add_clients() = stats(0, 3.0);
  ASSERT_OK(fed.MergeRewardStats(two, &merged));
  EXPECT_EQ(merged.global().count(), 8);
  v1::JoinRequest join;
  join.set_uav_id(1);
  v1::JoinResponse joined;
  ASSERT_OK(fed.Join(join, &joined));
  EXPECT_EQ(joined.global().SerializeAsString(), merged.global().SerializeAsString());
  // ComputeAdvantages over one UAV is refused the same way.
  v1::ComputeAdvantagesRequest adv;
  adv.set_interval(0);
  adv.mutable_states()->set_rows(static_cast<int>(env::StateSize(ConfigOf(HandDriven(ThreeUavYaml("scfl", 2))).run.env)));
  adv.mutable_states()->set_cols(2);
  for (int j = 0; j < 2 * adv.states().rows(); ++j) adv.mutable_states()->add_data(0.1);
  v1::ClientRewards* r = adv.add_clients();
  r->set_uav_id(1);
  r->mutable_rewards()->set_rows(1);
  r->mutable_rewards()->set_cols(env::kNumObjectives);
  for (int k = 0; k < env::kNumObjectives; ++k) r->mutable_rewards()->add_data(0.5);
  v1::ComputeAdvantagesResponse out;
  const absl::Status too_few = fed.ComputeAdvantages(adv, &out);
  EXPECT_EQ(too_few.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(too_few.message()), StartsWith("clients: UAV 0 is missing (2 of the 3"));
  *adv.add_clients() = *r;
  adv.mutable_clients(1)->set_uav_id(2);
  ASSERT_OK(fed.ComputeAdvantages(adv, &out));
  ASSERT_EQ(out.clients_size(), 2);
  EXPECT_EQ(out.clients(0).uav_id(), 1);
  EXPECT_EQ(out.clients(1).uav_id(), 2);
}

// --- Refusals -----------------------------------------------------------------------------------

class ConfiguredFederation : public testing::Test {
 protected:
  void SetUp() override { Init(HandDriven(TinyYaml("scfl"))); }

  // Configures the federation and two learners for `yaml` and stores 3 steps in every learner, so
  // that requests can be built from real data.
  void Init(const std::string& yaml) {
    yaml_ = yaml;
    merge_.Clear();
    h_ = std::make_unique<ServicesRun>(yaml_);
    h_->Setup();
    ASSERT_FALSE(HasFatalFailure());
    config_ = ConfigOf(yaml_);
    env::SwarmEnv env(config_.run.env);
    ASSERT_OK(env.Reset(env::EpisodeSeed(config_.seed, 0), config_.run.chain.phases[0]));
    states_ = nn::Matrix(env.state_dim(), 4);
    states_.col(0) = env.last().state.cast<nn::Scalar>();
    for (int t = 0; t < 3; ++t) {
      const nn::Matrix obs = env.last().observations.cast<nn::Scalar>();
      std::vector<int> actions;
      for (int i = 0; i < 2; ++i) {
        v1::ActRequest r;
        Column(obs, i, r.mutable_observation());
        v1::ActResponse a;
        ASSERT_OK(h_->learner(i).Act(r, &a));
        actions.push_back(a.action());
      }
      absl::StatusOr<const env::StepResult*> step = env.Step(actions);
      ASSERT_TRUE(step.ok());
      for (int i = 0; i < 2; ++i) {
        v1::ActRequest r;
        Column((*step)->rewards, i, r.mutable_feedback()->mutable_raw_reward());
        v1::ActResponse a;
        ASSERT_OK(h_->learner(i).Act(r, &a));
      }
      states_.col(t + 1) = (*step)->state.cast<nn::Scalar>();
    }
    for (int i = 0; i < 2; ++i) {
      v1::GetRewardStatsResponse local;
      ASSERT_OK(h_->learner(i).GetRewardStats({}, &local));
      v1::ClientRewardStats* c = merge_.add_clients();
      c->set_uav_id(i);
      *c->mutable_stats() = local.stats();
    }
    merge_.set_interval(0);
  }

  // Expects `status` to be `code` with a message starting with `field`, and the GBS unchanged.
  void ExpectRefused(const absl::Status& status, absl::StatusCode code, const std::string& field,
                     const std::string& before) {
    EXPECT_EQ(status.code(), code) << status;
    EXPECT_THAT(std::string(status.message()), StartsWith(field));
    EXPECT_TRUE(h_->Checkpoint() == before) << "the GBS changed after a refused call: " << status;
  }

  // Merges merge_ as the next interval's statistics and returns that interval's advantages
  // request (with its id).
  v1::ComputeAdvantagesRequest AdvantagesRequest() {
    const int64_t interval = h_->Status().intervals();
    merge_.set_interval(interval);
    v1::MergeRewardStatsResponse global;
    EXPECT_TRUE(h_->fed().MergeRewardStats(merge_, &global).ok());
    v1::ComputeAdvantagesRequest r;
    r.set_interval(interval);
    ToProto(states_, r.mutable_states());
    for (int i = 0; i < 2; ++i) {
      v1::NormaliseRewardsRequest nr;
      *nr.mutable_global() = global.global();
      v1::NormaliseRewardsResponse z;
      EXPECT_TRUE(h_->learner(i).NormaliseRewards(nr, &z).ok());
      v1::ClientRewards* c = r.add_clients();
      c->set_uav_id(i);
      *c->mutable_rewards() = z.rewards();
    }
    return r;
  }

  v1::SubmitGradientsRequest GradientsRequest() {
    v1::ComputeAdvantagesResponse adv;
    EXPECT_TRUE(h_->fed().ComputeAdvantages(AdvantagesRequest(), &adv).ok());
    v1::SubmitGradientsRequest submit;
    submit.set_round(h_->Status().rounds());
    for (int i = 0; i < 2; ++i) {
      v1::SetAdvantagesRequest r;
      *r.mutable_advantages() = adv.clients(i).advantages();
      r.set_clip_epsilon(0.2);
      r.set_entropy_coef(0.05);
      r.set_minibatch(8);
      v1::SetAdvantagesResponse resp;
      EXPECT_TRUE(h_->learner(i).SetAdvantages(r, &resp).ok());
      v1::ComputeUpdateResponse u;
      EXPECT_TRUE(h_->learner(i).ComputeUpdate({}, &u).ok());
      v1::ClientGradient* c = submit.add_clients();
      c->set_uav_id(i);
      *c->mutable_gradient() = u.gradient();
      c->set_num_samples(u.num_samples());
      *c->mutable_diagnostics() = u.diagnostics();
    }
    return submit;
  }

  std::string yaml_;
  experiment::RunConfig config_;
  std::unique_ptr<ServicesRun> h_;
  nn::Matrix states_;
  v1::MergeRewardStatsRequest merge_;
};

TEST_F(ConfiguredFederation, BadRewardStatsAreRefusedNamingTheField) {
  const std::string before = h_->Checkpoint();
  const auto code = absl::StatusCode::kInvalidArgument;
  v1::MergeRewardStatsResponse out;
  v1::MergeRewardStatsRequest r = merge_;
  r.mutable_clients(1)->set_uav_id(0);
  ExpectRefused(h_->fed().MergeRewardStats(r, &out), code, "clients[1].uav_id", before);
  r = merge_;
  r.mutable_clients(0)->set_uav_id(7);
  ExpectRefused(h_->fed().MergeRewardStats(r, &out), code, "clients[0].uav_id", before);
  r = merge_;
  r.mutable_clients()->RemoveLast();
  ExpectRefused(h_->fed().MergeRewardStats(r, &out), code, "clients: UAV 1 is missing", before);
  r = merge_;
  r.mutable_clients(1)->mutable_stats()->mutable_mean()->RemoveLast();
  ExpectRefused(h_->fed().MergeRewardStats(r, &out), code, "clients[1].stats.mean", before);
  r = merge_;
  r.mutable_clients(0)->mutable_stats()->set_m2(2, std::nan(""));
  ExpectRefused(h_->fed().MergeRewardStats(r, &out), code, "clients[0].stats.m2[2]", before);
  // Still serving: the good request goes through, in any order of arrival.
  r = merge_;
  r.mutable_clients()->SwapElements(0, 1);
  ASSERT_OK(h_->fed().MergeRewardStats(r, &out));
  EXPECT_EQ(out.global().count(), 2 * 3);
}

TEST_F(ConfiguredFederation, BadAdvantageRequestsAreRefusedNamingTheField) {
  const v1::ComputeAdvantagesRequest good = AdvantagesRequest();
  const std::string before = h_->Checkpoint();
  const auto code = absl::StatusCode::kInvalidArgument;
  v1::ComputeAdvantagesResponse out;
  v1::ComputeAdvantagesRequest r = good;
  ToProto(nn::Matrix(states_.topRows(states_.rows() - 1)), r.mutable_states());
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "states", before);
  r = good;
  ToProto(nn::Matrix(states_.leftCols(1)), r.mutable_states());
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "states: 1 columns", before);
  r = good;
  r.mutable_states()->set_data(5, std::numeric_limits<double>::infinity());
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "states", before);
  r = good;
  ToProto(nn::Matrix(states_.leftCols(3)), r.mutable_states());  // T = 2, rewards have T = 3
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "clients[0].rewards", before);
  r = good;
  r.mutable_clients(1)->mutable_rewards()->set_data(0, std::nan(""));
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "clients[1].rewards", before);
  r = good;
  r.mutable_clients()->RemoveLast();
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "clients: UAV 1 is missing", before);
  r = good;
  r.mutable_clients(0)->set_uav_id(1);
  ExpectRefused(h_->fed().ComputeAdvantages(r, &out), code, "clients[1].uav_id", before);
  ASSERT_OK(h_->fed().ComputeAdvantages(good, &out));
  ASSERT_EQ(out.clients_size(), 2);
  EXPECT_EQ(out.clients(1).advantages().rows(), 3);
  EXPECT_EQ(out.clients(1).advantages().cols(), 5);
  EXPECT_GT(out.critic_steps(), 0);
}

TEST_F(ConfiguredFederation, BadGradientsAreRefusedNamingTheField) {
  const v1::SubmitGradientsRequest good = GradientsRequest();
  const std::string before = h_->Checkpoint();
  const auto code = absl::StatusCode::kInvalidArgument;
  v1::SubmitGradientsResponse out;
  v1::SubmitGradientsRequest r;
  r.set_round(0);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients: empty", before);
  r = good;
  r.mutable_clients(1)->mutable_gradient()->RemoveLast();
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[1].gradient", before);
  r = good;
  r.mutable_clients(0)->set_gradient(4, std::nan(""));
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[0].gradient[4]", before);
  r = good;
  r.mutable_clients(1)->set_uav_id(0);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[1].uav_id", before);
  r = good;
  r.mutable_clients(1)->set_uav_id(-1);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[1].uav_id", before);
  r = good;
  r.mutable_clients(0)->set_num_samples(0);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[0].num_samples", before);
  r = good;
  r.mutable_clients(1)->clear_diagnostics();
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[1].diagnostics", before);
  r = good;
  r.mutable_clients(1)->mutable_diagnostics()->set_uav_id(0);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[1].diagnostics.uav_id", before);
  r = good;
  r.mutable_clients(0)->mutable_diagnostics()->set_entropy(std::nan(""));
  ExpectRefused(h_->fed().SubmitGradients(r, &out), code, "clients[0].diagnostics.entropy", before);

  // A subset of the clients is a valid round (a UAV that sent nothing is absent), in any order.
  r = good;
  r.mutable_clients()->SwapElements(0, 1);
  ASSERT_OK(h_->fed().SubmitGradients(r, &out));
  EXPECT_EQ(out.summary().round(), 0);
  ASSERT_EQ(out.summary().client_ids_size(), 2);
  EXPECT_EQ(out.summary().client_ids(0), 0);
  EXPECT_EQ(out.summary().client_ids(1), 1);
  r = good;
  r.mutable_clients()->RemoveLast();
  r.set_round(1);
  ASSERT_OK(h_->fed().SubmitGradients(r, &out));
  EXPECT_EQ(out.summary().round(), 1);
  EXPECT_EQ(out.summary().client_ids_size(), 1);
}

TEST_F(ConfiguredFederation, BadTaskEndsAreRefusedAndOutOfOrderIsAPrecondition) {
  const std::string before = h_->Checkpoint();
  v1::EndTaskResponse out;
  v1::EndTaskRequest r;
  r.set_interval(0);
  ExpectRefused(h_->fed().EndTask(r, &out), absl::StatusCode::kInvalidArgument, "task", before);
  r.set_task("urban");
  // Stage 3 needs a round to take the anchor from.
  ExpectRefused(h_->fed().EndTask(r, &out), absl::StatusCode::kFailedPrecondition,
                "GbsServer::EndTask", before);
  v1::ClientFisher* f = r.add_fishers();
  f->set_uav_id(0);
  f->set_count(1);
  ExpectRefused(h_->fed().EndTask(r, &out), absl::StatusCode::kInvalidArgument,
                "fishers: method scfl has no EWC", before);

  // A join with a bad id; calls a G-MAPPO GBS does not have.
  v1::JoinRequest join;
  join.set_uav_id(2);
  v1::JoinResponse joined;
  ExpectRefused(h_->fed().Join(join, &joined), absl::StatusCode::kInvalidArgument, "uav_id",
                before);
  v1::CentralActResponse acted;
  ExpectRefused(h_->fed().CentralAct({}, &acted), absl::StatusCode::kFailedPrecondition,
                "method scfl is a G-MAPPO method", before);
  // A bad config leaves the configured GBS as it was.
  v1::ConfigureFederationRequest bad;
  bad.mutable_config()->set_yaml(absl::StrReplaceAll(yaml_, {{"epochs: 2", "epochs: -1"}}));
  v1::ConfigureFederationResponse configured;
  ExpectRefused(h_->fed().Configure(bad, &configured), absl::StatusCode::kInvalidArgument,
                "config: training.epochs", before);
  bad.mutable_config()->set_yaml("run: {method: scfl, sed: 1}\n");
  ExpectRefused(h_->fed().Configure(bad, &configured), absl::StatusCode::kInvalidArgument,
                "config: run.sed", before);
}

TEST_F(ConfiguredFederation, EwcFishersAreValidatedAndMergedInIdOrder) {
  // Reconfigure as Fed-MAPPO w/ EWC and take one round so that a task can end.
  Init(HandDriven(TinyYaml("fed_mappo_ewc")));
  ASSERT_FALSE(HasFatalFailure());
  v1::SubmitGradientsResponse round;
  ASSERT_OK(h_->fed().SubmitGradients(GradientsRequest(), &round));
  std::vector<v1::GetFisherResponse> fishers(2);
  for (int i = 0; i < 2; ++i) ASSERT_OK(h_->learner(i).GetFisher({}, &fishers[i]));
  EXPECT_EQ(fishers[1].count(), 3);
  v1::EndTaskRequest good;
  good.set_task("urban");
  good.set_interval(1);
  for (int i = 1; i >= 0; --i) {  // arrival order does not matter
    v1::ClientFisher* f = good.add_fishers();
    f->set_uav_id(fishers[i].uav_id());
    *f->mutable_sum_sq() = fishers[i].sum_sq();
    f->set_count(fishers[i].count());
  }
  const std::string before = h_->Checkpoint();
  const auto code = absl::StatusCode::kInvalidArgument;
  v1::EndTaskResponse out;
  v1::EndTaskRequest r = good;
  r.mutable_fishers(0)->mutable_sum_sq()->RemoveLast();
  ExpectRefused(h_->fed().EndTask(r, &out), code, "fishers[0].sum_sq", before);
  r = good;
  r.mutable_fishers(1)->set_sum_sq(3, -1.0);
  ExpectRefused(h_->fed().EndTask(r, &out), code, "fishers[1].sum_sq", before);
  r = good;
  r.mutable_fishers(1)->set_count(-2);
  ExpectRefused(h_->fed().EndTask(r, &out), code, "fishers[1].count", before);
  r = good;
  r.mutable_fishers(1)->set_count(0);
  ExpectRefused(h_->fed().EndTask(r, &out), code, "fishers[1].count", before);
  r = good;
  r.mutable_fishers(1)->set_uav_id(1);
  ExpectRefused(h_->fed().EndTask(r, &out), code, "fishers[1].uav_id", before);
  ASSERT_OK(h_->fed().EndTask(good, &out));
  EXPECT_TRUE(out.ewc_consolidated());
  EXPECT_FALSE(out.anchor_stored());
  EXPECT_EQ(out.ewc_tasks(), 1);
  EXPECT_EQ(out.fisher_samples(), 6);
}

// --- Round ids ----------------------------------------------------------------------------------

// A repeated SubmitGradients (a retry after a lost reply) gets the same reply and is not applied
// again; another request under an applied id, an id ahead, a missing id and a stale id are refused
// naming `round`, the GBS unchanged.
TEST_F(ConfiguredFederation, RepeatedRoundIsAnsweredIdempotentlyAndOtherIdsAreRefused) {
  const v1::SubmitGradientsRequest good = GradientsRequest();
  ASSERT_TRUE(good.has_round());
  ASSERT_EQ(good.round(), 0);
  v1::SubmitGradientsResponse first;
  ASSERT_OK(h_->fed().SubmitGradients(good, &first));
  const std::string after = h_->Checkpoint();
  ASSERT_EQ(h_->Status().rounds(), 1);

  v1::SubmitGradientsResponse again;
  ASSERT_OK(h_->fed().SubmitGradients(good, &again));
  EXPECT_EQ(again.SerializeAsString(), first.SerializeAsString());
  EXPECT_TRUE(h_->Checkpoint() == after) << "a repeated round was applied again";
  EXPECT_EQ(h_->Status().rounds(), 1);

  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::SubmitGradientsResponse out;
  v1::SubmitGradientsRequest r = good;
  r.mutable_clients(0)->set_gradient(0, r.clients(0).gradient(0) + 1.0);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), pre,
                "round: 0 was already applied with another request", after);
  r = good;
  r.set_round(5);
  ExpectRefused(h_->fed().SubmitGradients(r, &out), pre, "round: 5 is ahead: 1 rounds done",
                after);
  r = good;
  r.clear_round();
  ExpectRefused(h_->fed().SubmitGradients(r, &out), absl::StatusCode::kInvalidArgument,
                "round: missing", after);

  // The next round goes through; the first one is now stale, even byte for byte.
  r = good;
  r.set_round(1);
  ASSERT_OK(h_->fed().SubmitGradients(r, &out));
  EXPECT_EQ(out.summary().round(), 1);
  const std::string two = h_->Checkpoint();
  ExpectRefused(h_->fed().SubmitGradients(good, &out), pre, "round: 0 is stale: 2 rounds done",
                two);
  EXPECT_EQ(h_->Status().rounds(), 2);
}

// The interval's calls: a repeated MergeRewardStats / ComputeAdvantages / EndTask gets the same
// reply with the statistics, the critic and the anchors unchanged; ids out of step are refused
// naming `interval`; no checkpoint while an interval is open.
TEST_F(ConfiguredFederation, RepeatedIntervalCallsAreIdempotentAndOutOfStepIdsAreRefused) {
  const auto pre = absl::StatusCode::kFailedPrecondition;
  const std::string fresh = h_->Checkpoint();
  v1::MergeRewardStatsResponse merged, out_merge;
  v1::MergeRewardStatsRequest m = merge_;
  m.set_interval(1);
  ExpectRefused(h_->fed().MergeRewardStats(m, &out_merge), pre, "interval: 1 is ahead", fresh);
  m.clear_interval();
  ExpectRefused(h_->fed().MergeRewardStats(m, &out_merge), absl::StatusCode::kInvalidArgument,
                "interval: missing", fresh);

  ASSERT_OK(h_->fed().MergeRewardStats(merge_, &merged));
  const std::string after_merge = h_->Checkpoint();
  ASSERT_OK(h_->fed().MergeRewardStats(merge_, &out_merge));
  EXPECT_EQ(out_merge.SerializeAsString(), merged.SerializeAsString());
  EXPECT_TRUE(h_->Checkpoint() == after_merge) << "repeated statistics were merged twice";
  EXPECT_EQ(merged.global().count(), 2 * 3);
  m = merge_;
  m.mutable_clients(0)->mutable_stats()->set_mean(0, 0.5);
  ExpectRefused(h_->fed().MergeRewardStats(m, &out_merge), pre,
                "interval: 0 was already applied with another request", after_merge);
  // The interval is open: no checkpoint, no task end.
  v1::CheckpointResponse ckpt;
  const absl::Status open = h_->fed().Checkpoint({}, &ckpt);
  EXPECT_EQ(open.code(), pre) << open;
  EXPECT_THAT(std::string(open.message()), HasSubstr("interval 0 is open"));
  v1::EndTaskRequest end;
  end.set_task("urban");
  end.set_interval(0);
  v1::EndTaskResponse ended;
  ExpectRefused(h_->fed().EndTask(end, &ended), pre, "interval: 0: interval 0 has begun",
                after_merge);

  // ComputeAdvantages of interval 0 (the helper merges again: a repeat, answered as before).
  const v1::ComputeAdvantagesRequest adv = AdvantagesRequest();
  ASSERT_EQ(adv.interval(), 0);
  EXPECT_TRUE(h_->Checkpoint() == after_merge);
  v1::ComputeAdvantagesResponse a1, a2;
  ASSERT_OK(h_->fed().ComputeAdvantages(adv, &a1));
  const std::string after_adv = h_->Checkpoint();
  ASSERT_EQ(h_->Status().intervals(), 1);
  ASSERT_OK(h_->fed().ComputeAdvantages(adv, &a2));
  EXPECT_EQ(a2.SerializeAsString(), a1.SerializeAsString());
  EXPECT_TRUE(h_->Checkpoint() == after_adv) << "the critic was fitted twice on one interval";
  EXPECT_EQ(h_->Status().intervals(), 1);
  v1::ComputeAdvantagesRequest other = adv;
  other.set_done(!adv.done());
  ExpectRefused(h_->fed().ComputeAdvantages(other, &a2), pre,
                "interval: 0 was already applied with another request", after_adv);
  other = adv;
  other.set_interval(3);
  ExpectRefused(h_->fed().ComputeAdvantages(other, &a2), pre, "interval: 3 is ahead", after_adv);
  ASSERT_OK(h_->fed().Checkpoint({}, &ckpt));  // between intervals again
  EXPECT_EQ(ckpt.interval(), 1);
  EXPECT_EQ(ckpt.round(), 0);

  // A round, then the task's end at 1 interval done: once.
  v1::SubmitGradientsRequest round;
  round.set_round(0);
  for (int i = 0; i < 2; ++i) {
    v1::SetAdvantagesRequest r;
    *r.mutable_advantages() = a1.clients(i).advantages();
    r.set_clip_epsilon(0.2);
    r.set_entropy_coef(0.05);
    r.set_minibatch(8);
    v1::SetAdvantagesResponse resp;
    ASSERT_OK(h_->learner(i).SetAdvantages(r, &resp));
    v1::ComputeUpdateResponse u;
    ASSERT_OK(h_->learner(i).ComputeUpdate({}, &u));
    v1::ClientGradient* c = round.add_clients();
    c->set_uav_id(i);
    *c->mutable_gradient() = u.gradient();
    c->set_num_samples(u.num_samples());
  }
  v1::SubmitGradientsResponse applied;
  ASSERT_OK(h_->fed().SubmitGradients(round, &applied));
  const std::string before_end = h_->Checkpoint();
  end.set_interval(0);
  ExpectRefused(h_->fed().EndTask(end, &ended), pre, "interval: 0 is stale", before_end);
  end.set_interval(2);
  ExpectRefused(h_->fed().EndTask(end, &ended), pre, "interval: 2 is ahead", before_end);
  end.set_interval(1);
  ASSERT_OK(h_->fed().EndTask(end, &ended));
  EXPECT_TRUE(ended.anchor_stored());
  EXPECT_EQ(ended.num_anchors(), 1);
  const std::string after_end = h_->Checkpoint();
  v1::EndTaskResponse ended_again;
  ASSERT_OK(h_->fed().EndTask(end, &ended_again));
  EXPECT_EQ(ended_again.SerializeAsString(), ended.SerializeAsString());
  EXPECT_TRUE(h_->Checkpoint() == after_end) << "a repeated task end stored a second anchor";
  EXPECT_EQ(h_->Status().num_anchors(), 1);
  v1::EndTaskRequest rural = end;
  rural.set_task("rural");
  ExpectRefused(h_->fed().EndTask(rural, &ended_again), pre,
                "interval: 1 was already applied with another request", after_end);
}

// A federation restored from a checkpoint expects exactly the ids after it: the round applied
// before the checkpoint is refused as stale (not doubled), the next one goes through (not lost).
TEST_F(ConfiguredFederation, RestoredFederationContinuesTheIdsOfItsCheckpoint) {
  const v1::SubmitGradientsRequest first = GradientsRequest();
  v1::SubmitGradientsResponse out;
  ASSERT_OK(h_->fed().SubmitGradients(first, &out));
  v1::CheckpointResponse saved;
  ASSERT_OK(h_->fed().Checkpoint({}, &saved));
  EXPECT_EQ(saved.round(), 1);
  EXPECT_EQ(saved.interval(), 1);

  // A new federation process: configured with the same run, restored from the checkpoint.
  FederationService restarted(nullptr);
  v1::ConfigureFederationRequest configure;
  configure.mutable_config()->set_yaml(yaml_);
  v1::ConfigureFederationResponse configured;
  ASSERT_OK(restarted.Configure(configure, &configured));
  v1::RestoreRequest restore;
  restore.set_state(saved.state());
  v1::RestoreResponse restored;
  ASSERT_OK(restarted.Restore(restore, &restored));
  EXPECT_EQ(restored.round(), 1);
  EXPECT_EQ(restored.interval(), 1);
  v1::JoinRequest join;
  v1::JoinResponse joined;
  ASSERT_OK(restarted.Join(join, &joined));
  EXPECT_EQ(joined.round(), 1);
  EXPECT_EQ(joined.interval(), 1);

  const absl::Status doubled = restarted.SubmitGradients(first, &out);
  EXPECT_EQ(doubled.code(), absl::StatusCode::kFailedPrecondition) << doubled;
  EXPECT_THAT(std::string(doubled.message()), StartsWith("round: 0 is stale: 1 rounds done"));
  EXPECT_TRUE(restarted.GbsStateForTesting() == saved.state());
  v1::MergeRewardStatsRequest stale = merge_;
  stale.set_interval(0);
  v1::MergeRewardStatsResponse merged;
  EXPECT_EQ(restarted.MergeRewardStats(stale, &merged).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(restarted.GbsStateForTesting() == saved.state());

  v1::SubmitGradientsRequest next = first;
  next.set_round(1);
  ASSERT_OK(restarted.SubmitGradients(next, &out));
  EXPECT_EQ(out.summary().round(), 1);
  stale.set_interval(1);
  ASSERT_OK(restarted.MergeRewardStats(stale, &merged));
}

TEST(FederationServiceTest, EveryCallBeforeConfigureIsAPrecondition) {
  FederationService fed(nullptr);
  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::JoinResponse a;
  EXPECT_EQ(fed.Join({}, &a).code(), pre);
  v1::MergeRewardStatsResponse b;
  EXPECT_EQ(fed.MergeRewardStats({}, &b).code(), pre);
  v1::ComputeAdvantagesResponse c;
  EXPECT_EQ(fed.ComputeAdvantages({}, &c).code(), pre);
  v1::SubmitGradientsResponse d;
  EXPECT_EQ(fed.SubmitGradients({}, &d).code(), pre);
  v1::EndTaskResponse e;
  EXPECT_EQ(fed.EndTask({}, &e).code(), pre);
  v1::CentralActResponse f;
  EXPECT_EQ(fed.CentralAct({}, &f).code(), pre);
  v1::CheckpointResponse g;
  EXPECT_EQ(fed.Checkpoint({}, &g).code(), pre);
  v1::RestoreResponse h;
  EXPECT_EQ(fed.Restore({}, &h).code(), pre);
  v1::FederationStatus status;
  ASSERT_OK(fed.GetStatus({}, &status));
  EXPECT_FALSE(status.configured());
}

TEST_F(ConfiguredFederation, CheckpointRestoreRoundTripsAndRefusesGarbage) {
  v1::SubmitGradientsResponse round;
  ASSERT_OK(h_->fed().SubmitGradients(GradientsRequest(), &round));
  v1::CheckpointResponse saved;
  ASSERT_OK(h_->fed().Checkpoint({}, &saved));
  EXPECT_EQ(saved.round(), 1);
  // Another round changes the GBS; restoring brings the saved one back bit for bit.
  v1::SubmitGradientsRequest again;
  *again.add_clients() = GradientsRequest().clients(0);
  again.set_round(1);
  ASSERT_OK(h_->fed().SubmitGradients(again, &round));
  EXPECT_FALSE(h_->Checkpoint() == saved.state());
  const std::string after = h_->Checkpoint();
  v1::RestoreRequest bad;
  bad.set_state(saved.state().substr(0, saved.state().size() / 2));
  v1::RestoreResponse restored;
  ExpectRefused(h_->fed().Restore(bad, &restored), absl::StatusCode::kInvalidArgument, "state",
                after);
  bad.set_state("not a checkpoint");
  ExpectRefused(h_->fed().Restore(bad, &restored), absl::StatusCode::kInvalidArgument, "state",
                after);
  v1::RestoreRequest good;
  good.set_state(saved.state());
  ASSERT_OK(h_->fed().Restore(good, &restored));
  EXPECT_EQ(restored.round(), 1);
  EXPECT_TRUE(h_->Checkpoint() == saved.state());
}

// --- The central planners -----------------------------------------------------------------------

// The loop run through the services drives a baseline's chain through CentralAct.
TEST(FederationServiceTest, CentralActReproducesTheEmbeddedBaselines) {
  for (const char* method : {"fed_maddpg", "static_kmeans", "kmeans_flying"}) {
    SCOPED_TRACE(method);
    const std::string yaml = TinyYaml(method);
    const experiment::RunConfig config = ConfigOf(yaml);
    const EmbeddedResult expected = RunEmbedded(yaml);
    ServicesRun h(yaml);
    h.Setup();
    h.Run();
    ASSERT_FALSE(testing::Test::HasFatalFailure());
    FederationService& fed = h.fed();
    const std::vector<experiment::EpisodeRow>& got = h.rows();
    ASSERT_EQ(got.size(), expected.rows.size());
    for (size_t e = 0; e < got.size(); ++e) {
      EXPECT_EQ(experiment::EpisodeCsvLine(got[e]), experiment::EpisodeCsvLine(expected.rows[e]))
          << "episode " << e;
    }
    ASSERT_FALSE(h.actions().empty());
    const std::vector<int>& first = h.actions()[0];

    // The first step's actions equal the direct calls of the baseline with the run's streams.
    const experiment::RunOptions& o = config.run;
    env::SwarmEnv env(o.env);
    ASSERT_OK(env.Reset(env::EpisodeSeed(o.seed, 0), o.chain.phases[0]));
    std::vector<int> direct;
    if (std::string(method) == "fed_maddpg") {
      EXPECT_GT(got[1].rounds, 0);  // it learned: warm-up 8 < 40 steps
      Rng init = Rng::Stream(o.seed, "maddpg_init");
      absl::StatusOr<baselines::FedMaddpg> m = baselines::FedMaddpg::Create(MaddpgOptionsOf(o), init);
      ASSERT_TRUE(m.ok());
      Rng rng = Rng::Stream(o.seed, "maddpg");
      direct = m->ActAll(env.last().observations.cast<nn::Scalar>(), true, rng);
      v1::FederationStatus status;
      ASSERT_OK(fed.GetStatus({}, &status));
      EXPECT_EQ(status.maddpg_updates(), got[0].rounds + got[1].rounds);
    } else if (std::string(method) == "static_kmeans") {
      direct.assign(o.env.num_uavs, baselines::kHover);  // placed at its centroids: it hovers
    } else {
      Rng rng = Rng::Stream(o.seed, "kmeans");
      absl::StatusOr<Eigen::MatrixXd> targets = baselines::PlaceUavs(
          env.users().positions(), 2, o.kmeans_altitude_m, baselines::BoundsOf(o.env), rng);
      ASSERT_TRUE(targets.ok());
      absl::StatusOr<std::vector<int>> match =
          baselines::MatchUavsToTargets(env.uav_positions(), *targets);
      ASSERT_TRUE(match.ok());
      direct = baselines::StaticKMeansActions(env.uav_positions(), *targets, *match,
                                              baselines::StepsOf(o.env));
    }
    EXPECT_EQ(first, direct);
  }
}

// A Fed-MADDPG federation after `steps` CentralAct steps of episode 0 (the last one pending).
struct MaddpgFixture {
  experiment::RunConfig config = ConfigOf(TinyYaml("fed_maddpg"));
  FederationService fed{nullptr};
  env::SwarmEnv env{config.run.env};

  v1::CentralActRequest Request(int t, bool with_rewards) {
    v1::CentralActRequest r;
    r.set_episode(0);
    r.set_t(t);
    ToProto(env.last().observations, r.mutable_observations());
    ToProto(env.last().state, r.mutable_state());
    if (with_rewards) ToProto(env.last().rewards, r.mutable_rewards());
    return r;
  }
  void Start(int steps) {
    v1::ConfigureFederationRequest cr;
    cr.mutable_config()->set_yaml(TinyYaml("fed_maddpg"));
    v1::ConfigureFederationResponse configured;
    ASSERT_OK(fed.Configure(cr, &configured));
    ASSERT_OK(env.Reset(env::EpisodeSeed(config.seed, 0), config.run.chain.phases[0]));
    for (int t = 0; t < steps; ++t) {
      v1::CentralActResponse a;
      ASSERT_OK(fed.CentralAct(Request(t, t > 0), &a));
      ASSERT_TRUE(env.Step(std::vector<int>(a.actions().begin(), a.actions().end())).ok());
    }
  }
};

TEST(FederationServiceTest, CentralActRefusalsNameTheFieldAndChangeNothing) {
  MaddpgFixture m;
  m.Start(3);  // step 2's transition is pending; the next request is t = 3 with rewards
  ASSERT_FALSE(testing::Test::HasFatalFailure());
  const auto code = absl::StatusCode::kInvalidArgument;
  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::CentralActResponse out;
  auto expect = [&](const v1::CentralActRequest& r, absl::StatusCode c, const std::string& field) {
    const absl::Status s = m.fed.CentralAct(r, &out);
    EXPECT_EQ(s.code(), c) << s;
    EXPECT_THAT(std::string(s.message()), StartsWith(field));
  };
  v1::CentralActRequest r = m.Request(3, true);
  r.mutable_observations()->set_rows(r.observations().rows() - 1);
  expect(r, code, "observations");
  r = m.Request(3, true);
  r.mutable_state()->RemoveLast();
  expect(r, code, "state");
  r = m.Request(3, true);
  r.mutable_rewards()->set_data(0, std::nan(""));
  expect(r, code, "rewards");
  r = m.Request(3, true);
  r.mutable_rewards()->set_rows(2);
  r.mutable_rewards()->set_cols(5);
  expect(r, code, "rewards");
  expect(m.Request(4, true), code, "t: episode 0 t 4");
  expect(m.Request(3, false), pre, "rewards: missing");
  r = m.Request(3, true);
  r.set_episode(-1);
  expect(r, code, "episode");
  // Checkpoints are refused while a transition is pending (it would be lost).
  v1::CheckpointResponse ckpt;
  EXPECT_EQ(m.fed.Checkpoint({}, &ckpt).code(), pre);

  // Nothing changed: the same run continued from here equals an untouched one.
  MaddpgFixture untouched;
  untouched.Start(3);
  for (MaddpgFixture* f : {&m, &untouched}) {
    v1::CentralActResponse a;
    ASSERT_OK(f->fed.CentralAct(f->Request(3, true), &a));
    ASSERT_TRUE(f->env.Step(std::vector<int>(a.actions().begin(), a.actions().end())).ok());
    v1::CentralActRequest fb = f->Request(4, true);
    fb.set_feedback_only(true);
    ASSERT_OK(f->fed.CentralAct(fb, &a));
    EXPECT_EQ(a.actions_size(), 0);
  }
  v1::CheckpointResponse a, b;
  ASSERT_OK(m.fed.Checkpoint({}, &a));
  ASSERT_OK(untouched.fed.Checkpoint({}, &b));
  EXPECT_TRUE(a.state() == b.state());

  // With nothing pending: rewards and feedback_only are out of order; a step resumes at the
  // feedback step or starts an episode at t = 0.
  expect(m.Request(5, true), pre, "rewards: no transition is pending");
  r = m.Request(4, false);
  r.set_feedback_only(true);
  expect(r, pre, "feedback_only");
  expect(m.Request(6, false), code, "t: 6");
  ASSERT_OK(m.fed.CentralAct(m.Request(4, false), &out));
  EXPECT_EQ(out.actions_size(), 2);
}

// A repeated CentralAct step (a retry after a lost reply) gets the same actions and stores no
// second transition: the run continued from it equals one that sent the step once.
TEST(FederationServiceTest, RepeatedCentralActStepIsAnsweredIdempotently) {
  MaddpgFixture m, once;
  m.Start(3);
  once.Start(3);
  ASSERT_FALSE(testing::Test::HasFatalFailure());
  v1::CentralActResponse first, again;
  ASSERT_OK(m.fed.CentralAct(m.Request(3, true), &first));
  ASSERT_OK(m.fed.CentralAct(m.Request(3, true), &again));
  EXPECT_EQ(again.SerializeAsString(), first.SerializeAsString());
  for (MaddpgFixture* f : {&m, &once}) {
    v1::CentralActResponse a;
    if (f == &once) ASSERT_OK(f->fed.CentralAct(f->Request(3, true), &a));
    if (f == &m) a = first;
    ASSERT_TRUE(f->env.Step(std::vector<int>(a.actions().begin(), a.actions().end())).ok());
    v1::CentralActRequest fb = f->Request(4, true);
    fb.set_feedback_only(true);
    ASSERT_OK(f->fed.CentralAct(fb, &a));
  }
  v1::CheckpointResponse a, b;
  ASSERT_OK(m.fed.Checkpoint({}, &a));
  ASSERT_OK(once.fed.Checkpoint({}, &b));
  EXPECT_TRUE(a.state() == b.state());
}

TEST(FederationServiceTest, MaddpgCheckpointRoundTrips) {
  MaddpgFixture m;
  m.Start(12);  // past the warm-up of 8: updates taken
  ASSERT_FALSE(testing::Test::HasFatalFailure());
  v1::CentralActRequest fb = m.Request(12, true);
  fb.set_feedback_only(true);
  v1::CentralActResponse out;
  ASSERT_OK(m.fed.CentralAct(fb, &out));
  EXPECT_TRUE(out.updated());
  v1::CheckpointResponse saved;
  ASSERT_OK(m.fed.Checkpoint({}, &saved));
  EXPECT_GT(saved.round(), 0);
  ASSERT_OK(m.fed.CentralAct(m.Request(12, false), &out));
  ASSERT_TRUE(m.env.Step(std::vector<int>(out.actions().begin(), out.actions().end())).ok());
  ASSERT_OK(m.fed.CentralAct(m.Request(13, true), &out));  // one more update
  v1::RestoreRequest bad;
  bad.set_state(saved.state().substr(0, 40));
  v1::RestoreResponse restored;
  const absl::Status refused = m.fed.Restore(bad, &restored);
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(refused.message()), StartsWith("state"));
  v1::RestoreRequest good;
  good.set_state(saved.state());
  ASSERT_OK(m.fed.Restore(good, &restored));  // also forgets the pending transition
  EXPECT_EQ(restored.round(), saved.round());
  v1::CheckpointResponse again;
  ASSERT_OK(m.fed.Checkpoint({}, &again));
  EXPECT_TRUE(again.state() == saved.state());
}

TEST(FederationServiceTest, KmeansRefusalsAndBaselinesHaveNoGbsCalls) {
  const experiment::RunConfig config = ConfigOf(TinyYaml("static_kmeans"));
  FederationService fed(nullptr);
  v1::ConfigureFederationRequest cr;
  cr.mutable_config()->set_yaml(TinyYaml("static_kmeans"));
  v1::ConfigureFederationResponse configured;
  ASSERT_OK(fed.Configure(cr, &configured));
  env::SwarmEnv env(config.run.env);
  ASSERT_OK(env.Reset(env::EpisodeSeed(config.seed, 0), config.run.chain.phases[0]));
  v1::CentralActRequest r;
  r.set_t(3);
  ToProto(Eigen::MatrixXd(env.uav_positions()), r.mutable_uav_positions());
  v1::CentralActResponse out;
  EXPECT_EQ(fed.CentralAct(r, &out).code(), absl::StatusCode::kFailedPrecondition);
  r.set_t(0);
  absl::Status s = fed.CentralAct(r, &out);  // no user positions
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), StartsWith("user_positions"));
  ToProto(Eigen::MatrixXd(env.users().positions()), r.mutable_user_positions());  // 2 x M, not 3 x M
  s = fed.CentralAct(r, &out);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), StartsWith("user_positions"));
  Eigen::MatrixXd users = Eigen::MatrixXd::Zero(3, env.users().size());
  users.topRows(2) = env.users().positions();
  ToProto(users, r.mutable_user_positions());
  ToProto(Eigen::MatrixXd(env.uav_positions().leftCols(1)), r.mutable_uav_positions());
  s = fed.CentralAct(r, &out);
  EXPECT_THAT(std::string(s.message()), StartsWith("uav_positions"));
  ToProto(Eigen::MatrixXd(env.uav_positions()), r.mutable_uav_positions());
  ASSERT_OK(fed.CentralAct(r, &out));
  EXPECT_EQ(out.actions_size(), 2);
  r.set_episode(1);
  r.set_t(1);
  s = fed.CentralAct(r, &out);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), StartsWith("episode"));

  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::JoinResponse joined;
  s = fed.Join({}, &joined);
  EXPECT_EQ(s.code(), pre);
  EXPECT_THAT(std::string(s.message()), HasSubstr("static_kmeans is a central-planner baseline"));
  v1::MergeRewardStatsResponse merged;
  EXPECT_EQ(fed.MergeRewardStats({}, &merged).code(), pre);
  v1::SubmitGradientsResponse round;
  EXPECT_EQ(fed.SubmitGradients({}, &round).code(), pre);
  v1::CheckpointResponse ckpt;
  EXPECT_EQ(fed.Checkpoint({}, &ckpt).code(), pre);
}

// --- The gRPC adapter ---------------------------------------------------------------------------

TEST(FederationGrpcServiceTest, ServesOverLoopbackAndKeepsServingAfterABadRequest) {
  Metrics metrics;
  FederationService service(&metrics);
  FederationGrpcService grpc_service(&service, &metrics);
  absl::StatusOr<std::unique_ptr<RunningServer>> server =
      StartServer({.name = "test", .listen = "127.0.0.1:0"}, {&grpc_service}, &metrics);
  ASSERT_TRUE(server.ok()) << server.status();
  auto stub = v1::FederationService::NewStub(
      grpc::CreateChannel((*server)->address(), grpc::InsecureChannelCredentials()));

  {  // a bad config: INVALID_ARGUMENT naming the key
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::ConfigureFederationRequest r;
    r.mutable_config()->set_yaml("training: {epochs: 0}\n");
    v1::ConfigureFederationResponse resp;
    const grpc::Status s = stub->Configure(&context, r, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), StartsWith("config: training.epochs"));
  }
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::ConfigureFederationRequest r;
    r.mutable_config()->set_yaml(TinyYaml("static_kmeans"));
    v1::ConfigureFederationResponse resp;
    ASSERT_TRUE(stub->Configure(&context, r, &resp).ok());
    EXPECT_EQ(resp.num_agents(), 2);
  }
  {  // the CentralAct stream: answers, then an error ends it with that status
    const experiment::RunConfig config = ConfigOf(TinyYaml("static_kmeans"));
    env::SwarmEnv env(config.run.env);
    ASSERT_OK(env.Reset(env::EpisodeSeed(config.seed, 0), config.run.chain.phases[0]));
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    auto stream = stub->CentralAct(&context);
    v1::CentralActRequest r;
    ToProto(Eigen::MatrixXd(env.uav_positions()), r.mutable_uav_positions());
    Eigen::MatrixXd users = Eigen::MatrixXd::Zero(3, env.users().size());
    users.topRows(2) = env.users().positions();
    ToProto(users, r.mutable_user_positions());
    v1::CentralActResponse resp;
    ASSERT_TRUE(stream->Write(r));
    ASSERT_TRUE(stream->Read(&resp));
    EXPECT_EQ(resp.actions_size(), 2);
    r.set_t(1);
    r.mutable_uav_positions()->set_cols(3);
    stream->Write(r);
    EXPECT_FALSE(stream->Read(&resp));
    const grpc::Status s = stream->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), StartsWith("uav_positions"));
  }
  {  // still serving
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::FederationStatus status;
    ASSERT_TRUE(stub->GetStatus(&context, {}, &status).ok());
    EXPECT_TRUE(status.configured());
    EXPECT_EQ(status.method(), "static_kmeans");
  }
  const std::string text = metrics.Serialize();
  EXPECT_THAT(text, HasSubstr("service=\"scfl.v1.FederationService\""));
  EXPECT_THAT(text, HasSubstr("CentralAct"));
  (*server)->Shutdown();
}

}  // namespace
}  // namespace scfl::services
