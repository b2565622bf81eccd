#include "core/experiment/trainer.h"

#include <cmath>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

TrainerOptions TinyOptions(uint64_t seed) {
  TrainerOptions o;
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

std::vector<EpisodeRow> RunOrDie(const TrainerOptions& o, const char* method) {
  auto t = Trainer::Create(o, *FindMethod(method));
  EXPECT_TRUE(t.ok()) << t.status();
  auto rows = t->Run();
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

TEST(TrainerTest, SameSeedGivesIdenticalRows) {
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

TEST(TrainerTest, EveryMethodRunsATinyChain) {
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

TEST(TrainerTest, TaskEndsFeedStage3AndEwcAsTheMethodSays) {
  struct Case {
    const char* method;
    int anchors;
    int ewc_tasks;
  };
  for (const Case& c : {Case{"scfl", 2, 0}, Case{"scfl_no_temporal", 0, 0},
                        Case{"fed_mappo_ewc", 0, 2}, Case{"fed_mappo", 0, 0}}) {
    SCOPED_TRACE(c.method);
    auto t = Trainer::Create(TinyOptions(3), *FindMethod(c.method));
    ASSERT_TRUE(t.ok());
    int rounds = 0, checked = 0;
    bool respected = true;
    t->set_round_observer([&](int episode, const RoundSummary& s) {
      ++rounds;
      for (size_t j = 0; j < s.anchor_dot_after.size(); ++j) {
        ++checked;
        respected &= s.anchor_dot_after[j] >= -1e-9 * s.anchor_norms[j] * s.update_norm_after;
      }
      EXPECT_EQ(s.client_ids, (std::vector<int>{0, 1}));
    });
    auto rows = t->Run();
    ASSERT_TRUE(rows.ok()) << rows.status();
    EXPECT_EQ(rounds, 16);
    ASSERT_NE(t->server(), nullptr);
    EXPECT_EQ(t->server()->anchors().size(), c.anchors);
    EXPECT_EQ(t->server()->ewc().num_tasks(), c.ewc_tasks);
    EXPECT_TRUE(respected);
    // Stage 3 constrains the second phase's 8 rounds against the first phase's anchor.
    EXPECT_EQ(checked, c.anchors > 0 ? 8 : 0);
  }
}

TEST(TrainerTest, RefusesBadOptions) {
  TrainerOptions o = TinyOptions(1);
  o.interval = 0;
  auto t = Trainer::Create(o, *FindMethod("scfl"));
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("interval"), std::string::npos);
  o = TinyOptions(1);
  o.chain.phases.clear();
  EXPECT_FALSE(Trainer::Create(o, *FindMethod("scfl")).ok());
}

}  // namespace
}  // namespace scfl::experiment
