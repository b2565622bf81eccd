// The GBS's global user map in the observation (SPEC 8, obs.global_grid = G_g).
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace scfl::env {
namespace {

SwarmEnv MakeEnv(const SwarmConfig& c) {
  auto e = SwarmEnv::Create(c);
  EXPECT_TRUE(e.ok()) << e.status();
  return *std::move(e);
}

SwarmConfig WithGlobalGrid(int gg) {
  SwarmConfig c;
  c.obs_global_grid = gg;
  return c;
}

TEST(GlobalGrid, SizeFormula) {
  EXPECT_EQ(ObservationSize(WithGlobalGrid(0)), 35);  // 6 + 3 (N-1) + 2 G^2 + 2, N = 4, G = 3
  EXPECT_EQ(ObservationSize(WithGlobalGrid(1)), 35 + 2);
  EXPECT_EQ(ObservationSize(WithGlobalGrid(4)), 35 + 32);
  SwarmConfig c = WithGlobalGrid(16);
  c.num_uavs = 2;
  c.initial_xy = {{500, 500}, {1500, 500}};
  c.obs_grid = 2;
  EXPECT_EQ(ObservationSize(c), 6 + 3 + 8 + 2 + 512);
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(1, RuralPhase(30, 1)).ok());
  EXPECT_EQ(env.obs_dim(), ObservationSize(c));
  EXPECT_EQ(env.last().observations.rows(), ObservationSize(c));
}

TEST(GlobalGrid, RangeIsValidated) {
  SwarmConfig c = WithGlobalGrid(17);
  EXPECT_NE(Validate(c).message().find("obs_global_grid"), std::string::npos);
  c.obs_global_grid = -1;
  EXPECT_FALSE(Validate(c).ok());
  c.obs_global_grid = 16;
  EXPECT_TRUE(Validate(c).ok());
}

// Users in known cells of a 2 x 2 map over [0, 2000]^2 (cells 0: x, y < 1000; 1: x >= 1000, y < 1000;
// 2: x < 1000, y >= 1000; 3: both >= 1000).
Eigen::Matrix2Xd KnownLayout() {
  Eigen::Matrix2Xd u(2, 8);
  u.col(0) << 100, 100;    // cell 0
  u.col(1) << 999, 10;     // cell 0
  u.col(2) << 500, 999.9;  // cell 0
  u.col(3) << 1000, 0;     // cell 1 (the cell border belongs to the upper cell)
  u.col(4) << 1000, 1000;  // cell 3
  u.col(5) << 2000, 2000;  // cell 3 (the far border clamps into the last cell)
  u.col(6) << 1500, 2000;  // cell 3
  u.col(7) << 1999, 1500;  // cell 3
  return u;                // cell 2 is empty
}

TEST(GlobalGrid, HandBuiltLayoutGivesTheCellSharesAndTheirUncoveredShares) {
  const double count[4] = {3, 1, 0, 4};
  for (double threshold : {1e-3, 1e15}) {  // everyone covered / nobody covered
    SwarmConfig c = WithGlobalGrid(2);
    c.channel.rate_threshold_bps = threshold;
    SwarmEnv env = MakeEnv(c);
    ASSERT_TRUE(env.Reset(1, RuralPhase(8, 1)).ok());
    ASSERT_TRUE(env.SetUsers(KnownLayout(), Eigen::VectorXd::Zero(8)).ok());
    const Eigen::MatrixXd& o = env.last().observations;
    ASSERT_EQ(o.rows(), 35 + 8);
    for (int i = 0; i < 4; ++i) {
      for (int cell = 0; cell < 4; ++cell) {
        EXPECT_EQ(o(35 + 2 * cell, i), count[cell] / 8.0) << cell;
        const double below = count[cell] > 0 && threshold > 1.0 ? 1.0 : 0.0;
        EXPECT_EQ(o(35 + 2 * cell + 1, i), below) << cell;
      }
    }
  }
  // The SPEC threshold: the below-shares are those of the evaluated rates, cell by cell.
  SwarmConfig c = WithGlobalGrid(2);
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(1, RuralPhase(8, 1)).ok());
  ASSERT_TRUE(env.SetUsers(KnownLayout(), Eigen::VectorXd::Zero(8)).ok());
  const auto& rate = env.snapshot().rate_bps;
  double below[4] = {0, 0, 0, 0};
  const int cell_of[8] = {0, 0, 0, 1, 3, 3, 3, 3};
  for (int u = 0; u < 8; ++u) below[cell_of[u]] += rate[u] < 1e6;
  for (int cell = 0; cell < 4; ++cell) {
    const double want = count[cell] > 0 ? below[cell] / count[cell] : 0.0;
    EXPECT_EQ(env.last().observations(35 + 2 * cell + 1, 2), want) << cell;
  }
}

TEST(GlobalGrid, CellSharesSumToOneAndEveryUavGetsTheSameMap) {
  SwarmEnv env = MakeEnv(WithGlobalGrid(5));
  ASSERT_TRUE(env.Reset(9, UrbanPhase(137, 1)).ok());
  Rng rng(3);
  std::vector<int> actions(4);
  for (int t = 0; t < 25; ++t) {
    for (auto& a : actions) a = static_cast<int>(rng.UniformInt(kNumActions));
    const StepResult& r = **env.Step(actions);
    const Eigen::MatrixXd map = r.observations.bottomRows(50);
    double share = 0.0, below_users = 0.0;
    for (int cell = 0; cell < 25; ++cell) {
      share += map(2 * cell, 0);
      EXPECT_GE(map(2 * cell + 1, 0), 0.0);
      EXPECT_LE(map(2 * cell + 1, 0), 1.0);
      below_users += map(2 * cell, 0) * map(2 * cell + 1, 0);
    }
    EXPECT_NEAR(share, 1.0, 1e-12);
    // share x below-share summed over the cells = the network's uncovered share, 1 - P_cov.
    EXPECT_NEAR(below_users, 1.0 - r.kpis.coverage, 1e-12);
    for (int i = 1; i < 4; ++i) EXPECT_EQ(map.col(i), map.col(0));
  }
}

TEST(GlobalGrid, OffGivesTodaysObservationExactly) {
  SwarmEnv off = MakeEnv(WithGlobalGrid(0));
  SwarmEnv on = MakeEnv(WithGlobalGrid(3));
  ASSERT_TRUE(off.Reset(3, UrbanPhase(100, 1)).ok());
  ASSERT_TRUE(on.Reset(3, UrbanPhase(100, 1)).ok());
  ASSERT_EQ(off.obs_dim(), 35);
  for (const std::vector<int>& a : std::vector<std::vector<int>>{{1, 3, 0, 5}, {2, 4, 6, 1}, {3, 1, 2, 0}}) {
    const StepResult& r0 = **off.Step(a);
    const StepResult& r1 = **on.Step(a);
    EXPECT_EQ(r1.observations.topRows(35), r0.observations);
    EXPECT_EQ(r1.rewards, r0.rewards);
    EXPECT_EQ(r1.state, r0.state);
  }
  // The observation of the first build at this step (captured before the option existed, with
  // -march=native; across instruction sets the last bits differ, hence 1e-12 relative).
  EXPECT_NEAR(off.last().observations.sum(), 13.239437536427591, 1e-12 * 13.24);
}

}  // namespace
}  // namespace scfl::env
