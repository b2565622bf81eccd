#include "core/env/swarm_env.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/env/energy.h"
#include "core/env/task_chain.h"

namespace scfl::env {
namespace {

SwarmEnv MakeEnv(const SwarmConfig& c = {}) {
  auto e = SwarmEnv::Create(c);
  EXPECT_TRUE(e.ok()) << e.status();
  return *std::move(e);
}

void ExpectConstraints(const SwarmEnv& env) {
  const auto& c = env.config();
  const auto& q = env.uav_positions();
  for (int i = 0; i < q.cols(); ++i) {
    ASSERT_GE(q(2, i), c.h_min_m);  // C1
    ASSERT_LE(q(2, i), c.h_max_m);
    ASSERT_GE(q(0, i), c.area.x_min);  // C2
    ASSERT_LE(q(0, i), c.area.x_max);
    ASSERT_GE(q(1, i), c.area.y_min);
    ASSERT_LE(q(1, i), c.area.y_max);
    for (int j = 0; j < i; ++j) ASSERT_GE((q.col(i) - q.col(j)).norm(), c.d_min_m);  // C3
  }
}

TEST(SwarmEnv, SizesFollowTheConfig) {
  SwarmConfig c;
  EXPECT_EQ(ObservationSize(c), 6 + 9 + 18 + 2);
  EXPECT_EQ(StateSize(c), 24 + 64);
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(7, UrbanPhase(60, 1)).ok());
  EXPECT_EQ(env.last().observations.rows(), env.obs_dim());
  EXPECT_EQ(env.last().observations.cols(), 4);
  EXPECT_EQ(env.last().state.size(), env.state_dim());
  EXPECT_EQ(env.last().rewards.rows(), kNumObjectives);
  EXPECT_EQ(env.users().size(), 60);
}

TEST(SwarmEnv, TenThousandRandomStepsKeepC1C2C3) {
  SwarmConfig c;
  // Start the UAVs packed in a corner, so that borders and separation are hit often.
  c.initial_xy = {{0, 0}, {25, 0}, {0, 25}, {25, 25}};
  SwarmEnv env = MakeEnv(c);
  Rng rng(123);
  std::vector<int> actions(4);
  const TaskChain chain = DefaultTaskChain(40, 50);
  int boundary = 0, collision = 0, steps = 0;
  for (int e = 0; steps < 10000; ++e) {
    ASSERT_TRUE(env.Reset(EpisodeSeed(5, e), chain.phases[e % 3]).ok());
    ExpectConstraints(env);
    for (bool done = false; !done && steps < 10000; ++steps) {
      for (auto& a : actions) a = static_cast<int>(rng.UniformInt(kNumActions));
      auto r = env.Step(actions);
      ASSERT_TRUE(r.ok());
      done = (*r)->done;
      boundary += (*r)->violations_boundary;
      collision += (*r)->violations_collision;
      ExpectConstraints(env);
      ASSERT_TRUE((*r)->observations.allFinite());
      ASSERT_TRUE((*r)->rewards.allFinite());
      ASSERT_TRUE((*r)->state.allFinite());
    }
  }
  EXPECT_GT(boundary, 0);   // the corner start does hit C1/C2...
  EXPECT_GT(collision, 0);  // ...and C3, and both are counted
}

TEST(SwarmEnv, MoveCancelledByC3IsCountedAndPenalised) {
  SwarmConfig c;
  c.initial_xy = {{500, 500}, {525, 500}, {1500, 1500}, {100, 1900}};
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(1, RuralPhase(40, 1)).ok());
  // UAV 1 moves +x to 510: 15 m from UAV 2 < d_min = 20 m -> cancelled.
  auto r = env.Step({1, 0, 0, 0});
  ASSERT_TRUE(r.ok());
  EXPECT_EQ((*r)->violations_collision, 1);
  EXPECT_DOUBLE_EQ(env.uav_positions()(0, 0), 500.0);
  EXPECT_DOUBLE_EQ((*r)->observations(3, 0), 0.0);  // hovered: zero velocity
  // Its energy is the hover power; the penalty lowers r_QoS by exactly penalty_collision.
  const double p_tx = std::pow(10.0, 2.3) / 1000.0;
  EXPECT_NEAR((*r)->energy_j[0], PropulsionPowerW(0.0) + p_tx, 1e-9);
  // A move out of D is clipped and counted as a C1/C2 violation.
  auto r2 = env.Step({0, 0, 0, 2});  // UAV 4: -x from 100 -> 90 fine
  ASSERT_TRUE(r2.ok());
  EXPECT_EQ((*r2)->violations_boundary, 0);
  for (int s = 0; s < 4; ++s) ASSERT_TRUE(env.Step({6, 0, 0, 0}).ok());  // -h from 100 to 80
  auto r3 = env.Step({6, 0, 0, 0});                                     // below H_min: clipped
  ASSERT_TRUE(r3.ok());
  EXPECT_EQ((*r3)->violations_boundary, 1);
  EXPECT_DOUBLE_EQ(env.uav_positions()(2, 0), 80.0);
}

TEST(SwarmEnv, RewardsAreConsistentWithTheNetwork) {
  SwarmConfig local;
  local.reward.scheme = RewardScheme::kLocal;  // the per-UAV definitions checked below
  SwarmEnv env = MakeEnv(local);
  ASSERT_TRUE(env.Reset(3, SuburbanPhase(100, 1)).ok());
  auto r = env.Step({1, 3, 0, 5});
  ASSERT_TRUE(r.ok());
  const auto& s = env.snapshot();
  const auto& w = env.config().reward.weights;
  double total = 0.0;
  for (int i = 0; i < 4; ++i) {
    double sum = 0.0;
    int served = 0, covered = 0;
    for (int u = 0; u < env.users().size(); ++u) {
      if (s.serving[u] != i + 1) continue;
      sum += s.rate_bps[u];
      ++served;
      covered += s.rate_bps[u] >= 1e6;
    }
    const double speed = (i < 2) ? 10.0 : 0.0;  // horizontal moves; +h is vertical
    const double power = PropulsionPowerW(speed) + std::pow(10.0, 2.3) / 1000.0;
    EXPECT_NEAR((*r)->rewards(0, i), sum / 1e6 / power, 1e-12);
    EXPECT_DOUBLE_EQ((*r)->rewards(2, i), (*r)->kpis.jfi_load);
    if (served > 0) EXPECT_DOUBLE_EQ((*r)->rewards(3, i), static_cast<double>(covered) / served);
    EXPECT_LE((*r)->rewards(4, i), 0.0);
    EXPECT_GE((*r)->rewards(4, i), -1.0);
    total += w.dot((*r)->rewards.col(i));
  }
  EXPECT_NEAR((*r)->total_reward, total, 1e-12);
}

TEST(SwarmEnv, SameSeedSameTrajectoryDifferentSeedDifferentUsers) {
  auto run = [](uint64_t seed) {
    SwarmEnv env = MakeEnv();
    EXPECT_TRUE(env.Reset(seed, UrbanPhase(100, 1)).ok());
    Rng policy(99);
    std::vector<double> trace;
    std::vector<int> actions(4);
    for (int t = 0; t < 200; ++t) {
      for (auto& a : actions) a = static_cast<int>(policy.UniformInt(kNumActions));
      auto r = env.Step(actions);
      trace.push_back((*r)->total_reward);
      trace.push_back((*r)->kpis.throughput_mbps);
      trace.push_back((*r)->state.sum());
    }
    return trace;
  };
  const auto a = run(11), b = run(11), c = run(12);
  EXPECT_EQ(a, b);  // bit-identical
  EXPECT_NE(a, c);
}

TEST(SwarmEnv, UsersDoNotDependOnActions) {
  SwarmEnv e1 = MakeEnv(), e2 = MakeEnv();
  ASSERT_TRUE(e1.Reset(21, UrbanPhase(80, 1)).ok());
  ASSERT_TRUE(e2.Reset(21, UrbanPhase(80, 1)).ok());
  for (int t = 0; t < 50; ++t) {
    ASSERT_TRUE(e1.Step({0, 0, 0, 0}).ok());
    ASSERT_TRUE(e2.Step({1, 4, 5, 2}).ok());
  }
  EXPECT_EQ(e1.users().positions(), e2.users().positions());
}

TEST(SwarmEnv, EpisodeEndsAtTheHorizonAndBadInputIsRefused) {
  SwarmConfig c;
  c.horizon = 3;
  SwarmEnv env = MakeEnv(c);
  EXPECT_EQ(env.Step({0, 0, 0, 0}).status().code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(env.Reset(1, RuralPhase(20, 1)).ok());
  auto wrong_count = env.Step({0, 0});
  ASSERT_FALSE(wrong_count.ok());
  EXPECT_NE(wrong_count.status().message().find("actions"), std::string::npos);
  auto wrong_value = env.Step({0, 7, 0, 0});
  ASSERT_FALSE(wrong_value.ok());
  EXPECT_NE(wrong_value.status().message().find("actions[1]"), std::string::npos);
  EXPECT_EQ(env.t(), 0);  // nothing applied
  EXPECT_FALSE((*env.Step({0, 0, 0, 0}))->done);
  EXPECT_FALSE((*env.Step({0, 0, 0, 0}))->done);
  EXPECT_TRUE((*env.Step({0, 0, 0, 0}))->done);
  EXPECT_EQ(env.Step({0, 0, 0, 0}).status().code(), absl::StatusCode::kFailedPrecondition);
  PhaseSpec bad = UrbanPhase(10, 1);
  bad.environment = "moon";
  auto s = env.Reset(1, bad);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("moon"), std::string::npos);
}

TEST(SwarmEnv, ConfigValidationNamesTheField) {
  SwarmConfig c;
  c.initial_xy = {{500, 500}, {505, 500}, {1500, 1500}, {100, 100}};
  auto s = Validate(c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("initial_xy"), std::string::npos);
  EXPECT_NE(s.message().find("C3"), std::string::npos);
  c = SwarmConfig{};
  c.h_init_m = 150;
  EXPECT_NE(Validate(c).message().find("h_init_m"), std::string::npos);
  c = SwarmConfig{};
  c.num_uavs = 3;
  EXPECT_NE(Validate(c).message().find("initial_xy"), std::string::npos);
}

TEST(SwarmEnv, StateOccupancyGridCountsEveryUser) {
  SwarmEnv env = MakeEnv();
  ASSERT_TRUE(env.Reset(4, UrbanPhase(137, 1)).ok());
  const auto& s = env.last().state;
  EXPECT_NEAR(s.tail(64).sum(), 1.0, 1e-12);
  EXPECT_GE(s.tail(64).minCoeff(), 0.0);
}

TEST(TaskChain, PhaseIndexing) {
  TaskChain chain = DefaultTaskChain(100, 2);
  chain.phases[1].episodes = 3;
  EXPECT_EQ(chain.total_episodes(), 7);
  EXPECT_EQ(chain.PhaseOf(0), 0);
  EXPECT_EQ(chain.PhaseOf(1), 0);
  EXPECT_EQ(chain.PhaseOf(2), 1);
  EXPECT_EQ(chain.PhaseOf(4), 1);
  EXPECT_EQ(chain.PhaseOf(5), 2);
  EXPECT_EQ(chain.EpisodeInPhase(4), 2);
  EXPECT_EQ(chain.EpisodeInPhase(6), 1);
  EXPECT_EQ(chain.phases[0].environment, "urban");
  EXPECT_EQ(chain.phases[1].environment, "suburban");
  EXPECT_EQ(chain.phases[2].environment, "suburban");
  EXPECT_TRUE(Validate(chain).ok());
  chain.phases[2].name = "urban";
  EXPECT_FALSE(Validate(chain).ok());
}

}  // namespace
}  // namespace scfl::env
