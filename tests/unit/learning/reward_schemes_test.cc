// The reward schemes of SPEC 6 (local, team, difference) against analytical values, the network
// KPIs of the same step and a brute-force re-evaluation of the network without each UAV.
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

SwarmConfig WithScheme(RewardScheme scheme, SwarmConfig c = {}) {
  c.reward.scheme = scheme;
  return c;
}

SwarmEnv MakeEnv(const SwarmConfig& c) {
  auto e = SwarmEnv::Create(c);
  EXPECT_TRUE(e.ok()) << e.status();
  return *std::move(e);
}

// |a - b| <= tol max(1, |a|, |b|): relative for large values, absolute near 0 (differences of KPIs).
::testing::AssertionResult Close(double a, double b, double tol = 1e-9) {
  const double scale = std::max({1.0, std::abs(a), std::abs(b)});
  if (std::abs(a - b) <= tol * scale) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << a << " vs " << b << " (diff " << a - b << ")";
}

// The network with UAV i's column deleted, evaluated from scratch (same users, same shadowing).
NetworkSnapshot SnapshotWithout(const SwarmEnv& env, int i) {
  const Eigen::Matrix3Xd& all = env.uav_positions();
  Eigen::Matrix3Xd uavs(3, all.cols() - 1);
  for (int j = 0, c = 0; j < all.cols(); ++j)
    if (j != i) uavs.col(c++) = all.col(j);
  NetworkSnapshot s;
  env.network().Evaluate(uavs, env.users().positions(), env.shadowing_gain(), &s);
  return s;
}

// Its KPIs.
Kpis BruteForceWithout(const SwarmEnv& env, int i) {
  return env.network().ComputeKpis(SnapshotWithout(env, i));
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

// ---------------------------------------------------------------------------------------------
// local: unchanged against values captured from the implementation before the schemes existed
// (commit e849788, built with -march=native). Bit for bit within one build; across instruction
// sets the doubles differ in the last bits (FMA contraction, Eigen's packet width: the pinned
// -march=x86-64-v3 gives other last bits than that build), so the check is to 1e-12 relative,
// far below any change of the formulas.
#define EXPECT_FIRST_BUILD(got, want) \
  EXPECT_NEAR((got), (want), 1e-12 * std::max(1.0, std::abs(static_cast<double>(want))))

TEST(RewardSchemes, LocalIsBitIdenticalToTheFirstBuild) {
  {
    SwarmEnv env = MakeEnv(WithScheme(RewardScheme::kLocal));
    ASSERT_TRUE(env.Reset(3, UrbanPhase(100, 1)).ok());
    const double totals[] = {2.4809699518134813, 2.6194280039378519, 2.5625785662530838};
    const std::vector<std::vector<int>> actions = {{1, 3, 0, 5}, {2, 4, 6, 1}, {3, 1, 2, 0}};
    for (size_t t = 0; t < actions.size(); ++t) {
      auto r = env.Step(actions[t]);
      ASSERT_TRUE(r.ok());
      EXPECT_FIRST_BUILD((*r)->total_reward, totals[t]) << t;
    }
    const double rewards[4][5] = {{0, 0, 0.42535091450446616, 0, -1},
                                  {0.44074104906480915, 0.60168649072493485, 0.42535091450446616, 1, -0.0},
                                  {0, 0, 0.42535091450446616, 0, -1},
                                  {0.67540570368711861, 0.86391456328325822, 0.42535091450446616,
                                   0.96666666666666667, -0.27681753364256406}};
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 5; ++k) EXPECT_FIRST_BUILD(env.last().rewards(k, i), rewards[i][k]) << i << " " << k;
    EXPECT_FIRST_BUILD(env.last().observations.sum(), 13.239437536427591);
  }
  {
    // UAVs around the GBS, all serving users.
    SwarmConfig c = WithScheme(RewardScheme::kLocal);
    c.initial_xy = {{900, 900}, {1100, 900}, {900, 1100}, {1100, 1100}};
    SwarmEnv env = MakeEnv(c);
    ASSERT_TRUE(env.Reset(11, SuburbanPhase(120, 1)).ok());
    const double totals[] = {4.582156906173382, 4.5658878634734261, 4.9184058494499538,
                             5.1256788780086975, 5.1185661095909083};
    for (int t = 0; t < 5; ++t) {
      auto r = env.Step({t % 7, (t + 3) % 7, 1, 4});
      ASSERT_TRUE(r.ok());
      EXPECT_FIRST_BUILD((*r)->total_reward, totals[t]) << t;
    }
    const double rewards[4][5] = {
        {0.1660282315372251, 0.90088210040109895, 0.68735083532219565, 0, -0.75992125665614663},
        {0.11809270483888447, 0.93580763752081131, 0.68735083532219565, 0.45000000000000001,
         -0.36071273115162833},
        {0.1275250706834711, 0.93493495379513369, 0.68735083532219565, 0.76923076923076927,
         -0.10281850435285771},
        {0.11170806900890529, 0.99523428160884853, 0.68735083532219565, 1, -0.0}};
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 5; ++k) EXPECT_FIRST_BUILD(env.last().rewards(k, i), rewards[i][k]) << i << " " << k;
    EXPECT_FIRST_BUILD(env.last().observations.sum(), 9.9192599729432889);
  }
  {
    // A corner start: boundary penalties on UAVs 1 and 2.
    SwarmConfig c = WithScheme(RewardScheme::kLocal);
    c.initial_xy = {{0, 0}, {25, 0}, {0, 25}, {25, 25}};
    SwarmEnv env = MakeEnv(c);
    ASSERT_TRUE(env.Reset(5, RuralPhase(40, 1)).ok());
    auto r = env.Step({2, 4, 6, 1});
    ASSERT_TRUE(r.ok());
    EXPECT_EQ((*r)->violations_boundary, 2);
    EXPECT_FIRST_BUILD((*r)->total_reward, -0.63981868207745096);
    const double rewards[4][5] = {{0, 0, 0.28119507908611602, -0.10000000000000001, -1},
                                  {0, 0, 0.28119507908611602, -0.10000000000000001, -1},
                                  {0, 0, 0.28119507908611602, 0, -1},
                                  {0.067946054153030913, 0.97037699990381265, 0.28119507908611602,
                                   0.7142857142857143, -0.076860128872036707}};
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 5; ++k) EXPECT_FIRST_BUILD(env.last().rewards(k, i), rewards[i][k]) << i << " " << k;
  }
}

// ---------------------------------------------------------------------------------------------
// team: the network KPIs of the same step, shared.

TEST(RewardSchemes, TeamComponentsAreTheNetworkKpisOfTheStep) {
  const TaskChain chain = DefaultTaskChain(90, 1);
  for (int p = 0; p < 3; ++p) {
    SwarmEnv local = MakeEnv(WithScheme(RewardScheme::kLocal));
    SwarmEnv team = MakeEnv(WithScheme(RewardScheme::kTeam));
    ASSERT_TRUE(local.Reset(40 + p, chain.phases[p]).ok());
    ASSERT_TRUE(team.Reset(40 + p, chain.phases[p]).ok());
    Rng policy(p);
    std::vector<int> actions(4);
    for (int t = 0; t < 30; ++t) {
      for (auto& a : actions) a = static_cast<int>(policy.UniformInt(kNumActions));
      const StepResult& l = **local.Step(actions);
      const StepResult& s = **team.Step(actions);
      if (s.violations_boundary + s.violations_collision > 0) continue;  // penalties: tested below
      const Kpis& k = s.kpis;
      const double r_min = team.snapshot().rate_bps.minCoeff();
      ASSERT_NEAR(r_min / 1e6, k.min_qos_mbps, 1e-12);
      for (int i = 0; i < 4; ++i) {
        EXPECT_EQ(s.rewards(kEe, i), l.rewards(kEe, i));  // r_EE as local
        EXPECT_EQ(s.rewards(kFair, i), k.jfi_rate);
        EXPECT_EQ(s.rewards(kLoad, i), k.jfi_load);
        EXPECT_EQ(s.rewards(kCov, i), k.coverage);
        EXPECT_NEAR(s.rewards(kQos, i), -std::max(0.0, 1.0 - k.min_qos_mbps), 1e-12);
      }
      // The observation (including its last entry, the local coverage share) ignores the scheme.
      EXPECT_EQ(s.observations, l.observations);
    }
  }
}

TEST(RewardSchemes, TeamQosIsZeroWhenEveryoneIsAboveTheThreshold) {
  SwarmConfig c = WithScheme(RewardScheme::kTeam);
  c.channel.rate_threshold_bps = 1.0;  // 1 bit/s: every user is covered
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(2, RuralPhase(50, 1)).ok());
  EXPECT_EQ(env.last().kpis.coverage, 1.0);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(env.last().rewards(kCov, i), 1.0);
    EXPECT_EQ(env.last().rewards(kQos, i), 0.0);
  }
}

// ---------------------------------------------------------------------------------------------
// difference: X - X_{-i} against a brute-force re-evaluation without UAV i.

TEST(RewardSchemes, DifferenceMatchesABruteForceReEvaluationWithoutEachUav) {
  Rng rng(2024);
  const char* environments[] = {"urban", "suburban", "dense_urban", "highrise"};
  int cases = 0, nonzero_cov = 0, served_by_uavs = 0;
  for (int trial = 0; trial < 240; ++trial) {
    SwarmConfig c = WithScheme(RewardScheme::kDifference);
    c.num_uavs = 1 + static_cast<int>(rng.UniformInt(6));
    c.initial_xy = SpreadXy(c.num_uavs);
    c.channel.shadowing_sigma_db = trial % 5 == 0 ? 0.0 : 8.0;
    // A threshold near the typical rate, so coverage changes often (and one at the SPEC value).
    c.channel.rate_threshold_bps = trial % 2 == 0 ? 1e6 : rng.Uniform(2e5, 5e6);
    SwarmEnv env = MakeEnv(c);
    const int m = 1 + static_cast<int>(rng.UniformInt(150));
    PhaseSpec phase = trial % 3 == 0 ? UrbanPhase(m, 1) : trial % 3 == 1 ? SuburbanPhase(m, 1) : RuralPhase(m, 1);
    phase.environment = environments[trial % 4];
    ASSERT_TRUE(env.Reset(1000 + trial, phase).ok());
    ASSERT_TRUE(env.SetUavPositions(RandomPositions(c, rng)).ok());
    // A few steps too, so that velocities and moved users are part of the cases.
    const int steps = static_cast<int>(rng.UniformInt(3));
    std::vector<int> actions(c.num_uavs);
    for (int t = 0; t < steps; ++t) {
      for (auto& a : actions) a = static_cast<int>(rng.UniformInt(kNumActions));
      ASSERT_TRUE(env.Step(actions).ok());
    }
    const StepResult& s = env.last();
    const Kpis& k = s.kpis;
    const double r_th = c.channel.rate_threshold_bps;
    const double r_min = env.snapshot().rate_bps.minCoeff();
    for (int i = 0; i < c.num_uavs; ++i) {
      const Kpis bf = BruteForceWithout(env, i);
      const Kpis& cf = env.reward_model().counterfactuals().without(i);
      ASSERT_TRUE(Close(cf.throughput_mbps, bf.throughput_mbps)) << trial << " " << i;
      ASSERT_TRUE(Close(cf.jfi_rate, bf.jfi_rate)) << trial << " " << i;
      ASSERT_EQ(cf.coverage, bf.coverage) << trial << " " << i;
      ASSERT_TRUE(Close(cf.min_qos_mbps, bf.min_qos_mbps)) << trial << " " << i;
      ASSERT_TRUE(Close(cf.jfi_load, bf.jfi_load)) << trial << " " << i;
      // The difference formulas of SPEC 6 (penalties only on steps with violations of UAV i; the
      // cases below have none when the step count is 0, and the check skips the others).
      const double pen_cov = s.rewards(kCov, i) - (k.coverage - bf.coverage);
      const double pen_qos = s.rewards(kQos, i) - (std::min(r_min, r_th) - std::min(bf.min_qos_mbps * 1e6, r_th)) / r_th;
      if (steps == 0) {
        EXPECT_TRUE(Close(pen_cov, 0.0)) << trial << " " << i;
        EXPECT_TRUE(Close(pen_qos, 0.0)) << trial << " " << i;
      } else {  // a penalty is a whole number of penalty units
        EXPECT_TRUE(Close(pen_cov / -c.reward.penalty_boundary, std::round(pen_cov / -c.reward.penalty_boundary)));
        EXPECT_TRUE(Close(pen_qos / -c.reward.penalty_collision, std::round(pen_qos / -c.reward.penalty_collision)));
      }
      EXPECT_TRUE(Close(s.rewards(kFair, i), k.jfi_rate - bf.jfi_rate)) << trial << " " << i;
      EXPECT_EQ(s.rewards(kLoad, i), k.jfi_load);
      ++cases;
      nonzero_cov += k.coverage != bf.coverage;
      served_by_uavs += env.snapshot().loads[i + 1];
    }
  }
  // The cases do exercise re-association and coverage changes.
  EXPECT_GT(cases, 500);
  EXPECT_GT(nonzero_cov, cases / 4);
  EXPECT_GT(served_by_uavs, 1000);
}

TEST(RewardSchemes, DifferenceEeAndLoadAreTheLocalOnes) {
  SwarmEnv local = MakeEnv(WithScheme(RewardScheme::kLocal));
  SwarmEnv diff = MakeEnv(WithScheme(RewardScheme::kDifference));
  ASSERT_TRUE(local.Reset(8, UrbanPhase(100, 1)).ok());
  ASSERT_TRUE(diff.Reset(8, UrbanPhase(100, 1)).ok());
  for (int t = 0; t < 20; ++t) {
    const std::vector<int> a = {t % 7, (t + 2) % 7, (t + 4) % 7, 1};
    const StepResult& l = **local.Step(a);
    const StepResult& d = **diff.Step(a);
    EXPECT_EQ(d.rewards.row(kEe), l.rewards.row(kEe));
    EXPECT_EQ(d.rewards.row(kLoad), l.rewards.row(kLoad));
    EXPECT_EQ(d.kpis.coverage, l.kpis.coverage);
    EXPECT_EQ(d.observations, l.observations);
  }
}

// A UAV that serves the only users it can help: removing it uncovers exactly them.
TEST(RewardSchemes, MovingOntoAnUncoveredHotspotRaisesCoverageAndTheDifferenceReward) {
  SwarmConfig c = WithScheme(RewardScheme::kDifference);
  c.initial_xy = {{300, 300}, {300, 1700}, {1700, 1700}, {1000, 1900}};
  SwarmEnv env = MakeEnv(c);
  ASSERT_TRUE(env.Reset(1, RuralPhase(100, 1)).ok());
  // 30 users in a hotspot at (1700, 300), far from every UAV; 70 on a grid over D, which load the GBS.
  Eigen::Matrix2Xd users(2, 100);
  for (int u = 0; u < 30; ++u) users.col(u) << 1700.0 + 10.0 * (u % 6 - 2.5), 300.0 + 10.0 * (u / 6 - 2.0);
  for (int u = 0; u < 70; ++u) users.col(30 + u) << 100.0 + 180.0 * (u % 10), 150.0 + 270.0 * (u / 10);
  ASSERT_TRUE(env.SetUsers(users, Eigen::VectorXd::Zero(100)).ok());
  const double r_th = c.channel.rate_threshold_bps;
  for (int u = 0; u < 30; ++u) ASSERT_LT(env.snapshot().rate_bps[u], r_th) << u;  // uncovered hotspot
  const double cov_before = env.last().kpis.coverage;
  const double r_cov_before = env.last().rewards(kCov, 3);

  Eigen::Matrix3Xd p = env.uav_positions();
  p.col(3) << 1700.0, 300.0, 100.0;  // UAV 4 flies over the hotspot
  ASSERT_TRUE(env.SetUavPositions(p).ok());
  for (int u = 0; u < 30; ++u) {
    ASSERT_EQ(env.snapshot().serving[u], 4) << u;
    ASSERT_GE(env.snapshot().rate_bps[u], r_th) << u;
  }
  const double cov_after = env.last().kpis.coverage;
  const double r_cov_after = env.last().rewards(kCov, 3);
  EXPECT_GT(cov_after, cov_before + 0.29);  // at least the 30 hotspot users
  EXPECT_GT(r_cov_after, r_cov_before + 0.29);
  // Without UAV 4 the hotspot falls back to the GBS and is uncovered again: its r_Cov is at least
  // the hotspot's share of the users.
  EXPECT_GE(r_cov_after, 0.3 - 1e-12);
  // The counterfactual without UAV 4 is the first layout but for UAV 4's interference there.
  EXPECT_NEAR(env.reward_model().counterfactuals().without(3).coverage, cov_before, 0.05);
  // Nobody else is credited for the hotspot: the other UAVs' r_Cov are far smaller.
  for (int i = 0; i < 3; ++i) EXPECT_LT(env.last().rewards(kCov, i), r_cov_after - 0.2) << i;
}

// ---------------------------------------------------------------------------------------------
// Penalties: subtracted in every scheme.

TEST(RewardSchemes, PenaltiesAreSubtractedInEveryScheme) {
  for (RewardScheme scheme : {RewardScheme::kLocal, RewardScheme::kTeam, RewardScheme::kDifference}) {
    SCOPED_TRACE(RewardSchemeName(scheme));
    SwarmConfig c = WithScheme(scheme);
    c.num_uavs = 2;
    c.initial_xy = {{0, 500}, {1000, 500}};
    SwarmConfig free = c;
    free.reward.penalty_boundary = free.reward.penalty_collision = 0.0;
    SwarmEnv a = MakeEnv(c), b = MakeEnv(free);
    ASSERT_TRUE(a.Reset(4, UrbanPhase(60, 1)).ok());
    ASSERT_TRUE(b.Reset(4, UrbanPhase(60, 1)).ok());
    const StepResult& ra = **a.Step({2, 0});  // UAV 1 flies out of D at x = 0: clipped (C2)
    const StepResult& rb = **b.Step({2, 0});
    ASSERT_EQ(ra.violations_boundary, 1);
    EXPECT_DOUBLE_EQ(ra.rewards(kCov, 0), rb.rewards(kCov, 0) - 0.1);
    EXPECT_EQ(ra.rewards(kCov, 1), rb.rewards(kCov, 1));
    EXPECT_EQ(ra.rewards(kQos, 0), rb.rewards(kQos, 0));
    // A C3 cancellation: UAV 2 at 25 m from UAV 1 wants to move to 15 m.
    Eigen::Matrix3Xd p(3, 2);
    p << 500, 525, 500, 500, 100, 100;
    ASSERT_TRUE(a.SetUavPositions(p).ok());
    ASSERT_TRUE(b.SetUavPositions(p).ok());
    const StepResult& ca = **a.Step({0, 2});
    const StepResult& cb = **b.Step({0, 2});
    ASSERT_EQ(ca.violations_collision, 1);
    EXPECT_DOUBLE_EQ(ca.rewards(kQos, 1), cb.rewards(kQos, 1) - 0.5);
    EXPECT_EQ(ca.rewards(kCov, 1), cb.rewards(kCov, 1));
    EXPECT_EQ(ca.rewards(kQos, 0), cb.rewards(kQos, 0));
  }
}

TEST(RewardSchemes, SchemeNames) {
  EXPECT_STREQ(RewardSchemeName(RewardScheme::kLocal), "local");
  EXPECT_STREQ(RewardSchemeName(RewardScheme::kTeam), "team");
  EXPECT_STREQ(RewardSchemeName(RewardScheme::kDifference), "difference");
  // The default is the scheme chosen by the SPEC 9 protocol (docs/learning.md).
  EXPECT_EQ(RewardParams{}.scheme, RewardScheme::kDifference);
}

// ---------------------------------------------------------------------------------------------
// load_credit (SPEC 6, env.reward.load_credit): `difference` gives r_Load = J_load - J_load_{-i} in
// every scheme, against J_load computed by hand from the loads of the step and of a brute-force
// re-evaluation of the network without UAV i (to 1e-12); `shared` keeps r_Load = J_load; nothing
// else changes.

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
  return SnapshotWithout(env, i).loads;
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
        ASSERT_TRUE(Close(d.kpis.jfi_load, j_load, 1e-12));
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
