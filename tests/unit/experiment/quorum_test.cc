// Quorum and rejoin in the training loop (core/experiment/roster.h, loop.h), on the embedded ports
// with one agent made to fail as a dead learner's calls fail: the loop leaves it out (its UAV
// hovers, the rounds are over the others) while the quorum holds, takes it back when the port says
// it may be back, and stops with QuorumLost below the quorum. No process, no timing.
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/experiment/embedded.h"
#include "core/experiment/loop.h"
#include "core/experiment/roster.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

// Three UAVs, two one-episode phases of 20 steps, intervals of 10 (2 epochs of 2 minibatches).
RunOptions ThreeUavs(int quorum) {
  RunOptions o;
  o.env.num_uavs = 3;
  o.env.initial_xy = {{600, 700}, {1400, 1300}, {1000, 400}};
  o.env.horizon = 20;
  o.chain.phases = {env::UrbanPhase(10, 2), env::RuralPhase(12, 2)};
  o.seed = 4;
  o.interval = 10;
  o.epochs = 2;
  o.minibatch = 8;
  o.actor_hidden = {16, 16};
  o.critic_hidden = {16, 16};
  o.critic_epochs = 2;
  o.critic_minibatch = 8;
  o.quorum = quorum;
  return o;
}

// The env port with every step's actions recorded.
class RecordingEnv final : public EnvPort {
 public:
  explicit RecordingEnv(EnvPort* env) : env_(env) {}
  absl::Status Reset(int episode) override { return env_->Reset(episode); }
  absl::Status Step(int t, const std::vector<int>& actions) override {
    actions_.push_back(actions);
    return env_->Step(t, actions);
  }
  int copies() const override { return env_->copies(); }
  const EnvView& view(int copy) const override { return env_->view(copy); }
  const std::vector<std::vector<int>>& actions() const { return actions_; }

 private:
  EnvPort* env_;
  std::vector<std::vector<int>> actions_;
};

// The embedded agents, with agent `victim` failing every call from its `kill_at`-th call of kind
// `kind` on (UNAVAILABLE, as a killed learner's), and reachable again `away` rollouts later.
class FlakyAgents final : public AgentsPort {
 public:
  FlakyAgents(AgentsPort* agents, int victim, std::string kind, int kill_at, int away)
      : a_(agents), victim_(victim), kind_(std::move(kind)), kill_at_(kill_at), away_(away) {}

  absl::Status Rollout(EnvPort& env, int t, int max_steps, const std::vector<int>& ids,
                       const std::function<absl::Status()>& on_step,
                       Dropouts* dropped) override {
    ++rollouts_;
    return a_->Rollout(env, t, max_steps, Alive("rollout", ids, dropped), on_step, dropped);
  }
  absl::StatusOr<PerAgent<IntervalStats>> RewardStats(const std::vector<int>& ids,
                                                      Dropouts* dropped) override {
    return a_->RewardStats(Alive("stats", ids, dropped), dropped);
  }
  absl::StatusOr<PerAgent<nn::Matrix>> Normalise(const std::vector<int>& ids,
                                                 const IntervalStats& global,
                                                 Dropouts* dropped) override {
    return a_->Normalise(Alive("normalise", ids, dropped), global, dropped);
  }
  absl::StatusOr<int> SetAdvantages(const PerAgent<nn::Matrix>& advantages,
                                    const rl::RoundSchedule& schedule, int minibatch,
                                    Dropouts* dropped) override {
    const std::vector<int> ids = Alive("advantages", advantages.ids, dropped);
    PerAgent<nn::Matrix> kept{.ids = ids};
    for (int j = 0; j < advantages.size(); ++j) {
      if (advantages.ids[j] != victim_ || !dead_) kept.values.push_back(advantages.values[j]);
    }
    return a_->SetAdvantages(kept, schedule, minibatch, dropped);
  }
  absl::Status ComputeUpdates(const std::vector<int>& ids, int epoch, int batch,
                              const nn::Vector* actor, std::vector<align::ClientUpdate>* uploads,
                              std::vector<LocalDiagnostics>* diagnostics,
                              Dropouts* dropped) override {
    return a_->ComputeUpdates(Alive("update", ids, dropped), epoch, batch, actor, uploads,
                              diagnostics, dropped);
  }
  absl::StatusOr<PerAgent<align::DiagonalFisher>> Fishers(const std::vector<int>& ids,
                                                          const nn::Vector* actor,
                                                          Dropouts* dropped) override {
    return a_->Fishers(Alive("fishers", ids, dropped), actor, dropped);
  }
  absl::Status EndInterval(const std::vector<int>& ids, const nn::Vector* actor,
                           Dropouts* dropped) override {
    return a_->EndInterval(Alive("end", ids, dropped), actor, dropped);
  }
  bool MayRejoin(int id) override {
    return !(id == victim_ && dead_) || rollouts_ >= killed_at_rollout_ + away_;
  }
  absl::Status Rejoin(int id, const JoinState& join) override {
    if (id == victim_) dead_ = false;
    rejoined_with_ = join;
    return a_->Rejoin(id, join);
  }
  const JoinState& rejoined_with() const { return rejoined_with_; }

 private:
  // `ids` without the victim once it is dead (it is reported dropped when it was asked).
  std::vector<int> Alive(const std::string& kind, const std::vector<int>& ids, Dropouts* dropped) {
    const bool asked = std::find(ids.begin(), ids.end(), victim_) != ids.end();
    if (asked && kind == kind_ && !dead_ && ++calls_ == kill_at_) {
      dead_ = true;
      killed_at_rollout_ = rollouts_;
    }
    if (!dead_ || !asked) return ids;
    dropped->push_back(Dropout{.id = victim_,
                               .why = absl::UnavailableError(absl::StrCat(
                                   "learner ", victim_, ": ", kind, ": Socket closed"))});
    std::vector<int> out;
    for (int i : ids) {
      if (i != victim_) out.push_back(i);
    }
    return out;
  }

  AgentsPort* a_;
  int victim_;
  std::string kind_;
  int kill_at_, away_;
  int calls_ = 0;
  int rollouts_ = 0;
  int killed_at_rollout_ = 0;
  bool dead_ = false;
  JoinState rejoined_with_;
};

struct Outcome {
  absl::Status status;
  std::vector<std::vector<int>> round_clients;  // client_ids of every round, in order
  std::vector<MembershipEvent> events;
  std::vector<std::vector<int>> actions;  // every env step's actions
  int episodes = 0;
};

Outcome RunFlaky(const RunOptions& o, const char* method, const std::string& kind, int kill_at,
                 int away, JoinState* rejoined_with = nullptr) {
  auto run = EmbeddedRun::Create(o, *FindMethod(method));
  EXPECT_TRUE(run.ok()) << run.status();
  LoopPorts ports = (*run)->ports();
  RecordingEnv env(ports.env);
  FlakyAgents agents(ports.agents, 1, kind, kill_at, away);
  ports.env = &env;
  ports.agents = &agents;
  Outcome out;
  LoopHooks hooks;
  hooks.on_round = [&](int, const std::string&, const RoundSummary& s) {
    out.round_clients.push_back(s.client_ids);
    return absl::OkStatus();
  };
  hooks.on_membership = [&](const MembershipEvent& e) { out.events.push_back(e); };
  hooks.on_episode = [&](const EpisodeRow&) {
    ++out.episodes;
    return absl::OkStatus();
  };
  out.status = RunLoop(o, *FindMethod(method), ports, hooks);
  out.actions = env.actions();
  if (rejoined_with != nullptr) *rejoined_with = agents.rejoined_with();
  return out;
}

TEST(QuorumTest, ADroppedAgentIsLeftOutHoversAndRejoinsWithTheCurrentActor) {
  // Learner 1 dies at its 2nd round of the first interval; it may be back 2 rollouts later.
  JoinState rejoined_with;
  const Outcome r = RunFlaky(ThreeUavs(2), "scfl", "update", 2, 2, &rejoined_with);
  ASSERT_TRUE(r.status.ok()) << r.status;
  EXPECT_EQ(r.episodes, 4);
  const std::vector<int> all = {0, 1, 2}, without = {0, 2};
  // 8 intervals x 4 rounds: round 0 with everyone, then without learner 1 (the rest of interval
  // 0 and the next 2 intervals), then everyone again from interval 3 on.
  ASSERT_EQ(r.round_clients.size(), 32u);
  EXPECT_EQ(r.round_clients[0], all);
  for (int k = 1; k < 12; ++k) EXPECT_EQ(r.round_clients[k], without) << "round " << k;
  for (int k = 12; k < 32; ++k) EXPECT_EQ(r.round_clients[k], all) << "round " << k;
  // The drop-out and the rejoin, with the present counts.
  ASSERT_EQ(r.events.size(), 2u);
  EXPECT_FALSE(r.events[0].joined);
  EXPECT_EQ(r.events[0].id, 1);
  EXPECT_EQ(r.events[0].call, "learner update");
  EXPECT_EQ(r.events[0].episode, 0);
  EXPECT_EQ(r.events[0].present, 2);
  EXPECT_EQ(r.events[0].quorum, 2);
  EXPECT_THAT(std::string(r.events[0].why.message()), HasSubstr("Socket closed"));
  EXPECT_TRUE(r.events[1].joined);
  EXPECT_EQ(r.events[1].episode, 1);  // interval 3 is episode 1's second
  EXPECT_EQ(r.events[1].present, 3);
  EXPECT_GT(rejoined_with.actor.size(), 0);  // the GBS's actor of that moment
  // ... and its observation statistics (normalisation is on by default): the rejoined agent
  // normalises as the others do from its first step, with every interval merged so far.
  EXPECT_EQ(rejoined_with.observations.num_objectives(), env::ObservationSize(ThreeUavs(2).env));
  EXPECT_GT(rejoined_with.observations.count(), 0);
  // UAV 1 hovers for the 20 steps of intervals 1 and 2 it missed; it moves otherwise.
  ASSERT_EQ(r.actions.size(), 80u);
  for (int t = 10; t < 30; ++t) EXPECT_EQ(r.actions[t][1], env::kHoverAction) << "step " << t;
  int moved = 0;
  for (int t = 30; t < 80; ++t) moved += r.actions[t][1] != env::kHoverAction;
  EXPECT_GT(moved, 0);
}

TEST(QuorumTest, AnAgentLostInTheRolloutHoversForTheInterval) {
  const Outcome r = RunFlaky(ThreeUavs(1), "fed_mappo_ewc", "rollout", 2, 1);
  ASSERT_TRUE(r.status.ok()) << r.status;
  ASSERT_GE(r.events.size(), 1u);
  EXPECT_EQ(r.events[0].call, "rollout");
  // Lost in interval 1's rollout, back from interval 3: UAV 1 hovers for steps 10-29 and the
  // rounds of intervals 1 and 2 have learners 0 and 2 only.
  for (int t = 10; t < 30; ++t) EXPECT_EQ(r.actions[t][1], env::kHoverAction);
  for (int k = 4; k < 12; ++k) EXPECT_EQ(r.round_clients[k], (std::vector<int>{0, 2}));
  EXPECT_EQ(r.round_clients[12], (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(r.round_clients[3], (std::vector<int>{0, 1, 2}));
}

TEST(QuorumTest, BelowTheQuorumTheLoopStopsNamingWhoAnsweredAgainstTheQuorum) {
  for (const char* kind : {"rollout", "stats", "normalise", "advantages", "update", "end"}) {
    SCOPED_TRACE(kind);
    const Outcome r = RunFlaky(ThreeUavs(3), "scfl", kind, 2, 1);
    ASSERT_FALSE(r.status.ok());
    EXPECT_TRUE(IsQuorumLost(r.status)) << r.status;
    EXPECT_EQ(r.status.code(), absl::StatusCode::kUnavailable);
    EXPECT_THAT(std::string(r.status.message()),
                HasSubstr("2 of 3 learners present, the quorum is 3 (federation.quorum)"));
    EXPECT_THAT(std::string(r.status.message()), HasSubstr("learner 1 dropped out: learner 1"));
    EXPECT_LT(r.episodes, 4);
  }
  // A quorum of 0 in RunOptions is every agent (what a config without the key resolves to).
  const Outcome r = RunFlaky(ThreeUavs(0), "scfl", "update", 1, 1);
  EXPECT_TRUE(IsQuorumLost(r.status)) << r.status;
}

TEST(QuorumTest, RosterCountsAndTheQuorumStatus) {
  Roster roster(4, 3);
  EXPECT_EQ(roster.num_present(), 4);
  roster.Drop(2);
  roster.Drop(2);  // no-op
  EXPECT_EQ(roster.num_present(), 3);
  EXPECT_EQ(roster.present_ids(), (std::vector<int>{0, 1, 3}));
  EXPECT_EQ(roster.absent_ids(), (std::vector<int>{2}));
  EXPECT_TRUE(roster.CheckQuorum("rollout", 0, {}).ok());
  roster.Drop(0);
  const absl::Status s = roster.CheckQuorum("rollout", 5, {Dropout{0, absl::UnavailableError("x")}});
  EXPECT_TRUE(IsQuorumLost(s));
  EXPECT_EQ(s.message(),
            "quorum lost in rollout of episode 5: 2 of 4 learners present, the quorum is 3 "
            "(federation.quorum); learner 0 dropped out: x");
  EXPECT_FALSE(IsQuorumLost(absl::UnavailableError("quorum lost")));
  roster.Join(2);
  EXPECT_TRUE(roster.present(2));
  EXPECT_TRUE(roster.CheckQuorum("rollout", 5, {}).ok());
}

}  // namespace
}  // namespace scfl::experiment
