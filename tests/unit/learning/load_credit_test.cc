// SPEC 6's load credit (env.reward.load_credit): `difference` gives r_Load = J_load - J_load_{-i}
// in every scheme (local, team, difference), against J_load computed by hand from the loads of the
// step and of a brute-force re-evaluation of the network without UAV i; `shared` keeps
// r_Load = J_load; nothing else changes.
#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "core/env/network.h"
#include "core/env/rewards.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace scfl::env {
namespace {

constexpr int kEe = 0, kFair = 1, kLoad = 2, kCov = 3, kQos = 4;

SwarmEnv MakeEnv(const SwarmConfig& c) {
  auto e = SwarmEnv::Create(c);
  EXPECT_TRUE(e.ok()) << e.status();
  return *std::move(e);
}

// |a - b| <= tol max(1, |a|, |b|).
::testing::AssertionResult Close(double a, double b, double tol = 1e-12) {
  const double scale = std::max({1.0, std::abs(a), std::abs(b)});
  if (std::abs(a - b) <= tol * scale) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << a << " vs " << b << " (diff " << a - b << ")";
}

// Random UAV positions satisfying C1-C3.
Eigen::Matrix3Xd RandomPositions(const SwarmConfig& c, Rng& rng) {
  Eigen::Matrix3Xd p(3, c.num_uavs);
  for (int i = 0; i < c.num_uavs; ++i) {
    for (bool ok = false; !ok;) {
      p.col(i) << rng.Uniform(c.area.x_min, c.area.x_max), rng.Uniform(c.area.y_min, c.area.y_max),
          rng.Uniform(c.h_min_m, c.h_max_m);
      ok = true;
      for (int j = 0; j < i; ++j) ok = ok && (p.col(i) - p.col(j)).norm() >= c.d_min_m;
    }
  }
  return p;
}

std::vector<Eigen::Vector2d> SpreadXy(int n) {
  std::vector<Eigen::Vector2d> xy;
  for (int i = 0; i < n; ++i) xy.emplace_back(200.0 + 300.0 * i, 200.0 + 250.0 * i);
  return xy;
}


// J_load of the loads, by hand: (sum M_k)^2 / (nodes sum M_k^2), 0 for a zero denominator.
double HandLoadJfi(const std::vector<int>& loads) {
  double sum = 0.0, sum_sq = 0.0;
  for (int l : loads) {
    sum += l;
    sum_sq += static_cast<double>(l) * l;
  }
  const double denom = static_cast<double>(loads.size()) * sum_sq;
  return denom > 0.0 ? sum * sum / denom : 0.0;
}

// The loads of the network with UAV i's column deleted, evaluated from scratch (N nodes).
std::vector<int> BruteForceLoadsWithout(const SwarmEnv& env, int i) {
  const Eigen::Matrix3Xd& all = env.uav_positions();
  Eigen::Matrix3Xd uavs(3, all.cols() - 1);
  for (int j = 0, c = 0; j < all.cols(); ++j)
    if (j != i) uavs.col(c++) = all.col(j);
  NetworkSnapshot s;
  env.network().Evaluate(uavs, env.users().positions(), env.shadowing_gain(), &s);
  return s.loads;
}

SwarmConfig WithLoadCredit(RewardScheme scheme, LoadCredit credit, SwarmConfig c = {}) {
  c.reward.scheme = scheme;
  c.reward.load_credit = credit;
  return c;
}

TEST(LoadCredit, DifferenceIsJLoadMinusTheCounterfactualWithoutEachUavInEveryScheme) {
  EXPECT_EQ(RewardParams{}.load_credit, LoadCredit::kShared);  // the first build's
  Rng rng(77);
  int cases = 0, nonzero = 0, negative = 0;
  for (RewardScheme scheme : {RewardScheme::kLocal, RewardScheme::kTeam, RewardScheme::kDifference}) {
    SCOPED_TRACE(RewardSchemeName(scheme));
    for (int trial = 0; trial < 20; ++trial) {
      SwarmConfig base;
      base.num_uavs = 2 + trial % 4;
      base.initial_xy = SpreadXy(base.num_uavs);
      const SwarmConfig cd = WithLoadCredit(scheme, LoadCredit::kDifference, base);
      const SwarmConfig cs = WithLoadCredit(scheme, LoadCredit::kShared, base);
      SwarmEnv diff = MakeEnv(cd), shared = MakeEnv(cs);
      const PhaseSpec phase = trial % 2 == 0 ? UrbanPhase(30 + trial, 1) : SuburbanPhase(30 + trial, 1);
      ASSERT_TRUE(diff.Reset(500 + trial, phase).ok());
      ASSERT_TRUE(shared.Reset(500 + trial, phase).ok());
      const Eigen::Matrix3Xd p = RandomPositions(cd, rng);
      ASSERT_TRUE(diff.SetUavPositions(p).ok());
      ASSERT_TRUE(shared.SetUavPositions(p).ok());
      std::vector<int> actions(base.num_uavs);
      for (int t = 0; t < 3; ++t) {
        if (t > 0) {
          for (auto& a : actions) a = static_cast<int>(rng.UniformInt(kNumActions));
          ASSERT_TRUE(diff.Step(actions).ok());
          ASSERT_TRUE(shared.Step(actions).ok());
        }
        const StepResult& d = diff.last();
        const StepResult& s = shared.last();
        const std::vector<int>& loads = diff.snapshot().loads;
        ASSERT_EQ(loads.size(), static_cast<size_t>(base.num_uavs + 1));
        const double j_load = HandLoadJfi(loads);
        ASSERT_TRUE(Close(d.kpis.jfi_load, j_load));
        for (int i = 0; i < base.num_uavs; ++i) {
          const std::vector<int> without = BruteForceLoadsWithout(diff, i);
          ASSERT_EQ(without.size(), loads.size() - 1);
          const double j_minus = HandLoadJfi(without);
          EXPECT_TRUE(Close(d.rewards(kLoad, i), j_load - j_minus, 1e-12)) << trial << " " << t << " " << i;
          EXPECT_EQ(s.rewards(kLoad, i), s.kpis.jfi_load) << trial << " " << t << " " << i;
          ++cases;
          nonzero += std::abs(j_load - j_minus) > 1e-3;
          negative += j_load - j_minus < -1e-3;
        }
        // Only r_Load changes: the other components, the KPIs and the observations are shared's.
        for (int k : {kEe, kFair, kCov, kQos}) EXPECT_EQ(d.rewards.row(k), s.rewards.row(k)) << k;
        EXPECT_EQ(d.kpis.jfi_load, s.kpis.jfi_load);
        EXPECT_EQ(d.observations, s.observations);
      }
    }
  }
  EXPECT_EQ(cases, 3 * 3 * 5 * (2 + 3 + 4 + 5));  // schemes x steps x trials x UAVs
  EXPECT_GT(nonzero, cases / 2);  // the credit differs between UAVs and from 0
  EXPECT_GT(negative, 0);         // a UAV can unbalance the loads
}

// A hand-made layout: two UAVs far from the GBS, one over a cluster of users, the other over
// nobody. Removing the idle UAV leaves every load as it is, so r_Load = J(N+1 nodes) - J(N nodes)
// of the same loads: -(sum M)^2 / (N (N+1) sum M^2).
TEST(LoadCredit, AnIdleUavIsChargedForTheNodeItAddsToTheBalance) {
  for (RewardScheme scheme : {RewardScheme::kLocal, RewardScheme::kTeam, RewardScheme::kDifference}) {
    SCOPED_TRACE(RewardSchemeName(scheme));
    SwarmConfig c = WithLoadCredit(scheme, LoadCredit::kDifference);
    c.num_uavs = 2;
    c.initial_xy = {{300, 300}, {1700, 1700}};
    c.channel.shadowing_sigma_db = 0.0;
    SwarmEnv env = MakeEnv(c);
    ASSERT_TRUE(env.Reset(3, RuralPhase(20, 1)).ok());
    // 12 users under UAV 1 at (300, 300), 8 next to the GBS at (1000, 1000); none near UAV 2.
    Eigen::Matrix2Xd users(2, 20);
    for (int u = 0; u < 12; ++u) users.col(u) << 300.0 + 5.0 * (u % 4), 300.0 + 5.0 * (u / 4);
    for (int u = 0; u < 8; ++u) users.col(12 + u) << 1000.0 + 5.0 * (u % 4), 1000.0 + 5.0 * (u / 4);
    ASSERT_TRUE(env.SetUsers(users, Eigen::VectorXd::Zero(20)).ok());
    const std::vector<int>& loads = env.snapshot().loads;
    ASSERT_EQ(loads, (std::vector<int>{8, 12, 0}));  // GBS, UAV 1, UAV 2
    // J_load = 20^2 / (3 (64 + 144)) = 400 / 624.
    EXPECT_TRUE(Close(env.last().kpis.jfi_load, 400.0 / 624.0, 1e-15));
    // UAV 2 (idle): J_{-2} = 400 / (2 208) = 400 / 416.
    EXPECT_TRUE(Close(env.last().rewards(kLoad, 1), 400.0 / 624.0 - 400.0 / 416.0, 1e-14));
    // UAV 1: its 12 users go to their next node (the GBS, UAV 2 being farther): loads (20, 0),
    // J_{-1} = 400 / (2 400) = 1/2.
    EXPECT_EQ(BruteForceLoadsWithout(env, 0), (std::vector<int>{20, 0}));
    EXPECT_TRUE(Close(env.last().rewards(kLoad, 0), 400.0 / 624.0 - 0.5, 1e-14));
    EXPECT_TRUE(Close(env.reward_model().counterfactuals().without(0).jfi_load, 0.5, 1e-15));
  }
}

}  // namespace
}  // namespace scfl::env
