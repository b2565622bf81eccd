// The training loop (core/experiment/loop.h) on the embedded ports: determinism, every method on a
// tiny chain, the task ends, the protocol of the agents' port (the broadcast actor travels with
// the next call), and refused options and ports.
#include "core/experiment/loop.h"

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/experiment/embedded.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

RunOptions TinyOptions(uint64_t seed) {
  RunOptions o;
  o.env.num_uavs = 2;
  o.env.initial_xy = {{600, 700}, {1400, 1300}};
  o.env.horizon = 20;
  o.chain.phases = {env::UrbanPhase(10, 1), env::RuralPhase(12, 1)};
  o.seed = seed;
  o.interval = 10;
  o.epochs = 2;
  o.minibatch = 8;
  o.actor_hidden = {16, 16};
  o.critic_hidden = {16, 16};
  o.critic_epochs = 2;
  o.critic_minibatch = 8;
  o.maddpg.actor_hidden = {16, 16};
  o.maddpg.critic_hidden = {16, 16};
  o.maddpg.batch_size = 8;
  o.maddpg.warmup = 8;
  o.maddpg.replay_capacity = 100;
  return o;
}

std::vector<EpisodeRow> RunOrDie(const RunOptions& o, const char* method) {
  auto rows = RunEmbedded(o, *FindMethod(method));
  EXPECT_TRUE(rows.ok()) << rows.status();
  return rows.ok() ? *rows : std::vector<EpisodeRow>{};
}

bool SameRow(const EpisodeRow& a, const EpisodeRow& b) {
  return a.method == b.method && a.seed == b.seed && a.phase == b.phase &&
         a.episode == b.episode && a.num_users == b.num_users &&
         a.kpis.throughput_mbps == b.kpis.throughput_mbps && a.kpis.jfi_rate == b.kpis.jfi_rate &&
         a.kpis.coverage == b.kpis.coverage && a.kpis.min_qos_mbps == b.kpis.min_qos_mbps &&
         a.kpis.jfi_load == b.kpis.jfi_load && a.total_reward == b.total_reward &&
         a.energy_j == b.energy_j && a.violations == b.violations && a.rounds == b.rounds;
}

TEST(LoopTest, SameSeedGivesIdenticalRows) {
  for (const char* method : {"scfl", "fed_maddpg"}) {
    SCOPED_TRACE(method);
    const auto a = RunOrDie(TinyOptions(5), method);
    const auto b = RunOrDie(TinyOptions(5), method);
    ASSERT_EQ(a.size(), 2u);
    ASSERT_EQ(b.size(), 2u);
    for (size_t e = 0; e < a.size(); ++e) EXPECT_TRUE(SameRow(a[e], b[e])) << e;
    const auto c = RunOrDie(TinyOptions(6), method);
    ASSERT_EQ(c.size(), 2u);
    EXPECT_NE(a[0].total_reward, c[0].total_reward);  // another seed, other users and actions
  }
}

TEST(LoopTest, EveryMethodRunsATinyChain) {
  for (const std::string& name : MethodNames()) {
    SCOPED_TRACE(name);
    const MethodSpec m = *FindMethod(name);
    const auto rows = RunOrDie(TinyOptions(2), name.c_str());
    ASSERT_EQ(rows.size(), 2u);
    EXPECT_EQ(rows[0].phase, "urban");
    EXPECT_EQ(rows[1].phase, "rural");
    EXPECT_EQ(rows[0].num_users, 10);
    EXPECT_EQ(rows[1].num_users, 12);
    for (const EpisodeRow& r : rows) {
      EXPECT_EQ(r.method, name);
      EXPECT_TRUE(std::isfinite(r.total_reward));
      EXPECT_GT(r.energy_j, 0.0);
      EXPECT_GE(r.kpis.coverage, 0.0);
      EXPECT_LE(r.kpis.coverage, 1.0);
      EXPECT_GT(r.kpis.jfi_load, 0.0);
      EXPECT_LE(r.kpis.jfi_load, 1.0 + 1e-12);
      EXPECT_GE(r.violations, 0);
      if (m.learner == LearnerKind::kMappo) {
        // 2 intervals x 2 epochs x ceil(10 / 8) minibatches.
        EXPECT_EQ(r.rounds, 8);
      } else if (m.learner == LearnerKind::kMaddpg) {
        EXPECT_GT(r.rounds, 0);
      } else {
        EXPECT_EQ(r.rounds, 0);
      }
    }
  }
}

TEST(LoopTest, TaskEndsFeedStage3AndEwcAsTheMethodSays) {
  struct Case {
    const char* method;
    int anchors;
    int ewc_tasks;
  };
  for (const Case& c : {Case{"scfl", 2, 0}, Case{"scfl_no_temporal", 0, 0},
                        Case{"fed_mappo_ewc", 0, 2}, Case{"fed_mappo", 0, 0}}) {
    SCOPED_TRACE(c.method);
    auto t = EmbeddedRun::Create(TinyOptions(3), *FindMethod(c.method));
    ASSERT_TRUE(t.ok());
    int rounds = 0, checked = 0, task_ends = 0;
    bool respected = true;
    LoopHooks hooks;
    hooks.on_task_end = [&](const std::string& task, const TaskEndSummary* end,
                            const std::string& checkpoint) {
      ++task_ends;
      EXPECT_NE(end, nullptr);
      EXPECT_EQ(end->task, task);
      EXPECT_FALSE(checkpoint.empty());
      return absl::OkStatus();
    };
    hooks.on_round = [&](int episode, const std::string& phase, const RoundSummary& s) {
      ++rounds;
      for (size_t j = 0; j < s.anchor_dot_after.size(); ++j) {
        ++checked;
        respected &= s.anchor_dot_after[j] >= -1e-9 * s.anchor_norms[j] * s.update_norm_after;
      }
      EXPECT_EQ(s.client_ids, (std::vector<int>{0, 1}));
      EXPECT_EQ(phase, episode == 0 ? "urban" : "rural");
      return absl::OkStatus();
    };
    ASSERT_TRUE((*t)->Run(hooks).ok());
    EXPECT_EQ(rounds, 16);
    EXPECT_EQ(task_ends, 2);
    ASSERT_NE((*t)->server(), nullptr);
    EXPECT_EQ((*t)->server()->anchors().size(), c.anchors);
    EXPECT_EQ((*t)->server()->ewc().num_tasks(), c.ewc_tasks);
    EXPECT_TRUE(respected);
    // Stage 3 constrains the second phase's 8 rounds against the first phase's anchor.
    EXPECT_EQ(checked, c.anchors > 0 ? 8 : 0);
  }
}

TEST(LoopTest, RefusesBadOptions) {
  RunOptions o = TinyOptions(1);
  o.interval = 0;
  auto t = EmbeddedRun::Create(o, *FindMethod("scfl"));
  ASSERT_FALSE(t.ok());
  EXPECT_EQ(t.status().message(), "training.interval: must be > 0");
  o = TinyOptions(1);
  o.chain.phases.clear();
  EXPECT_FALSE(EmbeddedRun::Create(o, *FindMethod("scfl")).ok());
}

TEST(LoopTest, RefusesPortsThatDoNotFitTheMethod) {
  const RunOptions o = TinyOptions(1);
  auto scfl = EmbeddedRun::Create(o, *FindMethod("scfl"));
  auto kmeans = EmbeddedRun::Create(o, *FindMethod("static_kmeans"));
  ASSERT_TRUE(scfl.ok() && kmeans.ok());
  LoopPorts both = (*scfl)->ports();
  both.planner = (*kmeans)->ports().planner;
  EXPECT_EQ(RunLoop(o, *FindMethod("scfl"), both, {}).code(), absl::StatusCode::kInvalidArgument);
  LoopPorts half = (*scfl)->ports();
  half.server = nullptr;
  EXPECT_EQ(RunLoop(o, *FindMethod("scfl"), half, {}).code(), absl::StatusCode::kInvalidArgument);
  LoopPorts none;
  EXPECT_EQ(RunLoop(o, *FindMethod("scfl"), none, {}).code(), absl::StatusCode::kInvalidArgument);
}

// The agents' port as the loop calls it, recorded: which calls carry the broadcast actor.
class RecordingAgents final : public AgentsPort {
 public:
  explicit RecordingAgents(AgentsPort* agents) : a_(agents) {}
  absl::Status Rollout(EnvPort& env, int t, int max_steps, const std::vector<int>& ids,
                       const std::function<absl::Status()>& on_step,
                       Dropouts* dropped) override {
    int steps = 0;
    absl::Status s = a_->Rollout(
        env, t, max_steps, ids,
        [&]() {
          ++steps;
          return on_step();
        },
        dropped);
    log_.push_back(absl::StrCat("rollout ", t, "+", max_steps, ": ", steps));
    return s;
  }
  absl::StatusOr<PerAgent<IntervalStats>> RewardStats(const std::vector<int>& ids,
                                                      Dropouts* dropped) override {
    log_.push_back("stats");
    return a_->RewardStats(ids, dropped);
  }
  absl::StatusOr<PerAgent<nn::Matrix>> Normalise(const std::vector<int>& ids,
                                                 const IntervalStats& global,
                                                 Dropouts* dropped) override {
    log_.push_back("normalise");
    return a_->Normalise(ids, global, dropped);
  }
  absl::StatusOr<int> SetAdvantages(const PerAgent<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch,
                                    Dropouts* dropped) override {
    log_.push_back("advantages");
    return a_->SetAdvantages(advantages, schedule, minibatch, dropped);
  }
  absl::Status ComputeUpdates(const std::vector<int>& ids, int epoch, int batch,
                              const nn::Vector* actor, std::vector<align::ClientUpdate>* uploads,
                              std::vector<LocalDiagnostics>* diagnostics,
                              Dropouts* dropped) override {
    log_.push_back(absl::StrCat("update ", epoch, ".", batch, actor != nullptr ? " +actor" : ""));
    return a_->ComputeUpdates(ids, epoch, batch, actor, uploads, diagnostics, dropped);
  }
  absl::StatusOr<PerAgent<align::DiagonalFisher>> Fishers(const std::vector<int>& ids,
                                                          const nn::Vector* actor,
                                                          Dropouts* dropped) override {
    log_.push_back(actor != nullptr ? "fishers +actor" : "fishers");
    return a_->Fishers(ids, actor, dropped);
  }
  absl::Status EndInterval(const std::vector<int>& ids, const nn::Vector* actor,
                           Dropouts* dropped) override {
    log_.push_back(actor != nullptr ? "end +actor" : "end");
    return a_->EndInterval(ids, actor, dropped);
  }
  bool MayRejoin(int id) override { return a_->MayRejoin(id); }
  absl::Status Rejoin(int id, const JoinState& join) override { return a_->Rejoin(id, join); }
  const std::vector<std::string>& log() const { return log_; }

 private:
  AgentsPort* a_;
  std::vector<std::string> log_;
};

TEST(LoopTest, TheBroadcastActorTravelsWithTheNextCallToTheAgents) {
  RunOptions o = TinyOptions(4);  // horizon 20, interval 10, minibatch 8, 2 epochs
  o.chain.phases = {env::UrbanPhase(10, 1)};
  for (const char* method : {"scfl", "fed_mappo_ewc"}) {
    SCOPED_TRACE(method);
    auto run = EmbeddedRun::Create(o, *FindMethod(method));
    ASSERT_TRUE(run.ok());
    LoopPorts ports = (*run)->ports();
    RecordingAgents agents(ports.agents);
    ports.agents = &agents;
    ASSERT_TRUE(RunLoop(o, *FindMethod(method), ports, {}).ok());
    // Per interval: 10 samples, minibatch 8: 2 batches per epoch, 2 epochs; the first round of an
    // interval starts from the actor the previous EndInterval delivered.
    const std::vector<std::string> rounds = {"stats", "normalise", "advantages", "update 0.0",
                                             "update 0.1 +actor", "update 1.0 +actor",
                                             "update 1.1 +actor"};
    std::vector<std::string> want = {"rollout 0+10: 10"};
    want.insert(want.end(), rounds.begin(), rounds.end());
    want.push_back("end +actor");
    want.push_back("rollout 10+10: 10");
    want.insert(want.end(), rounds.begin(), rounds.end());
    if (std::string(method) == "fed_mappo_ewc") {
      want.insert(want.end(), {"fishers +actor", "end"});  // the Fisher at the new actor
    } else {
      want.push_back("end +actor");
    }
    EXPECT_EQ(agents.log(), want);
  }
}

}  // namespace
}  // namespace scfl::experiment
