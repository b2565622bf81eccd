#include "core/env/network.h"

#include <cmath>

#include <gtest/gtest.h>

namespace scfl::env {
namespace {

NetworkModel Model(const char* env = "urban") {
  NetworkParams p;
  p.los = *LosEnvironmentByName(env);
  return NetworkModel(p);
}

Eigen::Matrix3Xd Uavs(std::initializer_list<Eigen::Vector3d> list) {
  Eigen::Matrix3Xd m(3, list.size());
  int i = 0;
  for (const auto& v : list) m.col(i++) = v;
  return m;
}

Eigen::Matrix2Xd Users(std::initializer_list<Eigen::Vector2d> list) {
  Eigen::Matrix2Xd m(2, list.size());
  int i = 0;
  for (const auto& v : list) m.col(i++) = v;
  return m;
}

TEST(Jfi, EdgeCases) {
  const double equal[] = {3.0, 3.0, 3.0, 3.0};
  EXPECT_DOUBLE_EQ(Jfi(equal, 4), 1.0);
  const double one[] = {5.0, 0.0, 0.0, 0.0};
  EXPECT_DOUBLE_EQ(Jfi(one, 4), 0.25);  // 1/n when one takes all
  const double zeros[] = {0.0, 0.0};
  EXPECT_DOUBLE_EQ(Jfi(zeros, 2), 0.0);  // denominator 0 -> 0
  EXPECT_DOUBLE_EQ(Jfi(nullptr, 0), 0.0);
  const double two[] = {1.0, 3.0};
  EXPECT_DOUBLE_EQ(Jfi(two, 2), 16.0 / 20.0);
}

TEST(Network, ReceivedPowerEqualsDbBudget) {
  const NetworkModel m = Model("urban");
  const LosEnvironment e = *LosEnvironmentByName("urban");
  for (double r : {0.0, 50.0, 400.0, 1500.0}) {
    const double expect_dbm = 23.0 + 2.0 - UavPathLossDb(r, 100.0, e, 2e9);
    EXPECT_NEAR(MwToDbm(m.UavRxMw(r, 100.0)), expect_dbm, 1e-10) << r;
  }
  const double d = 500.0;
  EXPECT_NEAR(MwToDbm(m.GbsRxMw(d, NetworkModel::ShadowingGain(4.0))),
              43.0 + 15.0 - GbsPathLossDb(d, 4.0, ChannelParams{}), 1e-10);
}

// One UAV at (600, 1000, 100) and two users; values computed independently in the dB domain
// from the SPEC 2 formulas.
TEST(Network, HandComputedSinrAndRateOneUavTwoUsers) {
  const NetworkModel m = Model("urban");
  NetworkSnapshot s;
  m.Evaluate(Uavs({{600, 1000, 100}}), Users({{600, 1000}, {1000, 1300}}), Eigen::VectorXd::Ones(2), &s);
  ASSERT_EQ(s.serving.size(), 2u);
  EXPECT_EQ(s.serving[0], 1);  // under the UAV
  EXPECT_EQ(s.serving[1], 0);  // closer to the GBS
  EXPECT_NEAR(10 * std::log10(s.sinr[0]), 17.09629528309759, 1e-9);
  EXPECT_NEAR(10 * std::log10(s.sinr[1]), 17.998114066539976, 1e-9);
  EXPECT_NEAR(s.rate_bps[0] / 1e6, 114.14298970969948, 1e-8);
  EXPECT_NEAR(s.rate_bps[1] / 1e6, 120.03079453794713, 1e-8);
  EXPECT_EQ(s.loads, (std::vector<int>{1, 1}));
  const Kpis k = m.ComputeKpis(s);
  EXPECT_NEAR(k.throughput_mbps, 114.14298970969948 + 120.03079453794713, 1e-7);
  EXPECT_NEAR(k.min_qos_mbps, 114.14298970969948, 1e-8);
  EXPECT_DOUBLE_EQ(k.coverage, 1.0);
  EXPECT_NEAR(k.jfi_load, 4.0 / (2.0 * 2.0), 1e-15);  // loads (1, 1) over N+1 = 2 nodes
}

TEST(Network, StrongestPowerAssociationAndEqualBandwidthShare) {
  const NetworkModel m = Model("suburban");
  // Three users right under UAV 2, one under UAV 1, one next to the GBS.
  NetworkSnapshot s;
  m.Evaluate(Uavs({{300, 300, 100}, {1700, 1700, 100}}),
             Users({{1700, 1700}, {1705, 1700}, {1700, 1695}, {300, 300}, {1000, 1001}}), Eigen::VectorXd::Ones(5),
             &s);
  EXPECT_EQ(s.serving, (std::vector<int>{2, 2, 2, 1, 0}));
  EXPECT_EQ(s.loads, (std::vector<int>{1, 1, 3}));
  // Each of UAV 2's users gets a third of B.
  EXPECT_NEAR(s.rate_bps[0], 20e6 / 3.0 * std::log2(1.0 + s.sinr[0]), 1e-6);
  EXPECT_NEAR(s.rate_bps[3], 20e6 * std::log2(1.0 + s.sinr[3]), 1e-6);
  // Every node interferes (full buffer): the SINR denominator is noise + all other nodes' power.
  for (int u = 0; u < 5; ++u) {
    const int k = s.serving[u];
    double interference = 0.0;
    for (int j = 0; j < 3; ++j)
      if (j != k) interference += s.rx_mw(u, j);
    EXPECT_NEAR(s.sinr[u], s.rx_mw(u, k) / (s.noise_mw + interference), 1e-12 * s.sinr[u]);
    for (int j = 0; j < 3; ++j) EXPECT_GE(s.rx_mw(u, k), s.rx_mw(u, j));
  }
  const Kpis k = m.ComputeKpis(s);
  EXPECT_NEAR(k.jfi_load, 25.0 / (3.0 * 11.0), 1e-15);
}

TEST(Network, InterferenceFromAnIdleUavLowersSinr) {
  const NetworkModel m = Model("urban");
  NetworkSnapshot one, two;
  const Eigen::Matrix2Xd users = Users({{400, 400}});
  m.Evaluate(Uavs({{400, 400, 100}}), users, Eigen::VectorXd::Ones(1), &one);
  // A second UAV 300 m away serves no one but still transmits.
  m.Evaluate(Uavs({{400, 400, 100}, {700, 400, 100}}), users, Eigen::VectorXd::Ones(1), &two);
  EXPECT_EQ(two.loads[2], 0);
  EXPECT_LT(two.sinr[0], one.sinr[0]);
  const double extra = m.UavRxMw(300.0, 100.0);
  EXPECT_NEAR(1.0 / two.sinr[0] - 1.0 / one.sinr[0], extra / one.rx_mw(0, 1), 1e-12);
}

TEST(Network, TiesGoToTheLowestIndex) {
  const NetworkModel m = Model("urban");
  NetworkSnapshot s;
  // Two UAVs symmetric about the user: identical received power.
  m.Evaluate(Uavs({{100, 200, 100}, {300, 200, 100}}), Users({{200, 200}}), Eigen::VectorXd::Ones(1), &s);
  ASSERT_DOUBLE_EQ(s.rx_mw(0, 1), s.rx_mw(0, 2));
  EXPECT_EQ(s.serving[0], 1);
}

TEST(Network, ShadowingMovesUsersToTheUav) {
  const NetworkModel m = Model("urban");
  NetworkSnapshot clear, shadowed;
  const auto uavs = Uavs({{1300, 1000, 100}});
  const auto users = Users({{1150, 1000}});
  m.Evaluate(uavs, users, Eigen::VectorXd::Constant(1, NetworkModel::ShadowingGain(-10.0)), &clear);
  m.Evaluate(uavs, users, Eigen::VectorXd::Constant(1, NetworkModel::ShadowingGain(20.0)), &shadowed);
  EXPECT_EQ(clear.serving[0], 0);
  EXPECT_EQ(shadowed.serving[0], 1);
}

TEST(Network, KpisOnKnownRates) {
  const NetworkModel m = Model();
  NetworkSnapshot s;
  s.rate_bps.resize(4);
  s.rate_bps << 0.5e6, 1e6, 2e6, 4e6;
  s.loads = {1, 3, 0};
  const Kpis k = m.ComputeKpis(s);
  EXPECT_DOUBLE_EQ(k.throughput_mbps, 7.5);
  EXPECT_DOUBLE_EQ(k.coverage, 0.75);  // R >= 1 Mbit/s, the threshold included
  EXPECT_DOUBLE_EQ(k.min_qos_mbps, 0.5);
  EXPECT_NEAR(k.jfi_rate, 56.25 / (4.0 * 21.25), 1e-15);
  EXPECT_NEAR(k.jfi_load, 16.0 / (3.0 * 10.0), 1e-15);
}

}  // namespace
}  // namespace scfl::env
