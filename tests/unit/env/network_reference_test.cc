// NetworkModel::Evaluate against its unoptimised formulation, bit for bit.
//
// ReferenceEvaluate is the Evaluate of 0e54a1c (before the issue-22 speed-up), copied verbatim with
// the Cephes atan it used: one Eigen expression per quantity, each into its own array, the
// association user by user. The optimised Evaluate (the association over packets of users, the
// counterfactuals' per-user inputs formed on the way) must give the same bits for every M (the
// remainder M mod 4 decides which users go through Eigen's vectorised exp/log and which through
// std::exp/std::log, so every remainder is covered), every environment and UAV positions
// anywhere, including right above a user (elevation 90 degrees, atan(+inf)) and at the GBS.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "core/env/channel.h"
#include "core/env/network.h"

namespace scfl::env {
namespace {

struct RefAtanScratch {
  Eigen::ArrayXd x, xr, y0, bits, z, p, q;
};

template <typename Derived>
void RefAtanNonNegative(const Eigen::ArrayBase<Derived>& x_in, RefAtanScratch* scratch,
                        Eigen::ArrayXd* out) {
  constexpr double kT3P8 = 2.41421356237309504880;  // tan(3 pi / 8)
  constexpr double kPio2 = 1.57079632679489661923;
  constexpr double kPio4 = 0.78539816339744830962;
  constexpr double kMoreBits = 6.123233995736765886130e-17;
  RefAtanScratch& s = *scratch;
  s.x = x_in;
  const Eigen::ArrayXd& x = s.x;
  const auto big = (x > kT3P8);
  const auto mid = (x > 0.66) && !(x > kT3P8);
  s.xr = big.select(-1.0 / x, mid.select((x - 1.0) / (x + 1.0), x));
  s.y0 = big.select(Eigen::ArrayXd::Constant(x.size(), kPio2),
                    mid.select(Eigen::ArrayXd::Constant(x.size(), kPio4), 0.0));
  s.bits = big.select(Eigen::ArrayXd::Constant(x.size(), kMoreBits),
                      mid.select(Eigen::ArrayXd::Constant(x.size(), 0.5 * kMoreBits), 0.0));
  const Eigen::ArrayXd& xr = s.xr;
  s.z = xr * xr;
  const Eigen::ArrayXd& z = s.z;
  s.p = ((((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z - 7.500855792314704667340e1) * z -
          1.228866684490136173410e2) * z - 6.485021904942025371773e1);
  s.q = (((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z + 4.328810604912902668951e2) * z +
          4.853903996359136964868e2) * z + 1.945506571482613964425e2);
  *out = s.y0 + (xr + xr * z * s.p / s.q + s.bits);
}

struct RefSnapshot {
  Eigen::MatrixXd rx_mw;
  Eigen::VectorXd total_mw;
  std::vector<int> serving;
  Eigen::VectorXd sinr;
  Eigen::VectorXd rate_bps;
  std::vector<int> loads;
  double noise_mw = 0.0;
};

void ReferenceEvaluate(const NetworkParams& params, const Eigen::Matrix3Xd& uavs,
                       const Eigen::Matrix2Xd& users, const Eigen::VectorXd& shadowing_gain,
                       RefSnapshot* out) {
  const auto& c = params.channel;
  const double lambda_over_4pi = kSpeedOfLight / (4.0 * kPi * c.carrier_hz);
  const double uav_scale_mw_ = DbmToMw(c.uav_tx_dbm + c.uav_gain_dbi) * lambda_over_4pi * lambda_over_4pi;
  const double gbs_scale_mw_ = DbmToMw(c.gbs_tx_dbm + c.gbs_gain_dbi - FsplDb(c.gbs_d_ref_m, c.carrier_hz));
  const double noise_mw_ = DbmToMw(NoiseDbm(c));
  const int n = static_cast<int>(uavs.cols());
  const int m = static_cast<int>(users.cols());
  const int nodes = n + 1;
  out->rx_mw.resize(m, nodes);
  out->total_mw.resize(m);
  out->serving.resize(m);
  out->sinr.resize(m);
  out->rate_bps.resize(m);
  out->loads.assign(nodes, 0);
  out->noise_mw = noise_mw_;
  if (m == 0) return;
  struct {
    Eigen::ArrayXd ux, uy, d2, r2, psi, p_los, excess_db;
    RefAtanScratch atan;
  } w;
  w.ux = users.row(0).transpose().array();
  w.uy = users.row(1).transpose().array();
  const Eigen::ArrayXd& ux = w.ux;
  const Eigen::ArrayXd& uy = w.uy;
  const Eigen::Vector3d& g = params.gbs_position;
  {
    w.d2 = ((ux - g.x()).square() + (uy - g.y()).square() + g.z() * g.z())
               .max(c.gbs_d_ref_m * c.gbs_d_ref_m) / (c.gbs_d_ref_m * c.gbs_d_ref_m);
    out->rx_mw.col(0) = gbs_scale_mw_ * (-0.5 * c.gbs_kappa * w.d2.log()).exp() * shadowing_gain.array();
  }
  const auto& e = params.los;
  constexpr double kLn10Over10 = 0.23025850929940458;
  constexpr double kRadToDeg = 180.0 / kPi;
  for (int i = 0; i < n; ++i) {
    const double h = uavs(2, i);
    w.r2 = (ux - uavs(0, i)).square() + (uy - uavs(1, i)).square();
    RefAtanNonNegative(h / w.r2.sqrt(), &w.atan, &w.psi);
    w.psi *= kRadToDeg;
    w.p_los = 1.0 / (1.0 + e.a * (-e.b * (w.psi - e.a)).exp());
    w.excess_db = e.eta_nlos_db + w.p_los * (e.eta_los_db - e.eta_nlos_db);
    out->rx_mw.col(i + 1) = uav_scale_mw_ / (w.r2 + h * h) * (-kLn10Over10 * w.excess_db).exp();
  }
  for (int u = 0; u < m; ++u) {
    double best = out->rx_mw(u, 0), total = best;
    int best_k = 0;
    for (int k = 1; k < nodes; ++k) {
      const double p = out->rx_mw(u, k);
      total += p;
      if (p > best) {
        best = p;
        best_k = k;
      }
    }
    double interference = 0.0;
    for (int k = 0; k < nodes; ++k)
      if (k != best_k) interference += out->rx_mw(u, k);
    out->total_mw[u] = total;
    out->serving[u] = best_k;
    out->sinr[u] = best / (noise_mw_ + interference);
    ++out->loads[best_k];
  }
  out->rate_bps = out->sinr.array().log1p() * (c.bandwidth_hz / std::log(2.0));
  for (int u = 0; u < m; ++u) out->rate_bps[u] /= out->loads[out->serving[u]];
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

template <typename A, typename B>
::testing::AssertionResult SameBitsAll(const char* what, const A& a, const B& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << what << ": sizes differ";
  for (Eigen::Index i = 0; i < a.size(); ++i)
    if (!SameBits(a.data()[i], b.data()[i]))
      return ::testing::AssertionFailure() << what << "[" << i << "]: " << a.data()[i] << " vs " << b.data()[i];
  return ::testing::AssertionSuccess();
}

void ExpectSame(const NetworkSnapshot& s, const RefSnapshot& r, int m) {
  EXPECT_TRUE(SameBitsAll("rx_mw", s.rx_mw, r.rx_mw)) << "M = " << m;
  EXPECT_TRUE(SameBitsAll("total_mw", s.total_mw, r.total_mw)) << "M = " << m;
  EXPECT_TRUE(SameBitsAll("sinr", s.sinr, r.sinr)) << "M = " << m;
  EXPECT_TRUE(SameBitsAll("rate_bps", s.rate_bps, r.rate_bps)) << "M = " << m;
  EXPECT_EQ(s.serving, r.serving) << "M = " << m;
  EXPECT_EQ(s.loads, r.loads) << "M = " << m;
  EXPECT_TRUE(SameBits(s.noise_mw, r.noise_mw));
  // The counterfactuals' per-user inputs, as the unoptimised Counterfactuals::Compute formed them:
  // the interference summed in node order without the serving node, the strongest other node.
  const int nodes = static_cast<int>(r.rx_mw.cols());
  for (int u = 0; u < m; ++u) {
    const int best = r.serving[u];
    double interference = 0.0, second_p = -std::numeric_limits<double>::infinity();
    int second = -1;
    for (int k = 0; k < nodes; ++k) {
      if (k == best) continue;
      const double p = r.rx_mw(u, k);
      interference += p;
      if (p > second_p) {
        second_p = p;
        second = k;
      }
    }
    ASSERT_TRUE(SameBits(s.serving_mw[u], r.rx_mw(u, best))) << "M = " << m << ", user " << u;
    ASSERT_TRUE(SameBits(s.interference_mw[u], interference)) << "M = " << m << ", user " << u;
    ASSERT_TRUE(SameBits(s.second_mw[u], second_p)) << "M = " << m << ", user " << u;
    ASSERT_EQ(s.second[u], second) << "M = " << m << ", user " << u;
  }
}

NetworkParams Params(const char* environment) {
  NetworkParams p;
  p.los = *LosEnvironmentByName(environment);
  return p;
}

TEST(NetworkReference, EvaluateEqualsTheUnoptimisedFormulationBitForBit) {
  Rng rng(2026);
  NetworkSnapshot s;  // reused across sizes, as the env does
  for (const char* env : {"urban", "suburban", "dense_urban", "highrise"}) {
    const NetworkModel model(Params(env));
    for (int m = 1; m <= 150; ++m) {
      for (int n : {1, 4, 7}) {
        Eigen::Matrix3Xd uavs(3, n);
        for (int i = 0; i < n; ++i) uavs.col(i) << rng.Uniform(0, 2000), rng.Uniform(0, 2000), rng.Uniform(80, 120);
        Eigen::Matrix2Xd users(2, m);
        Eigen::VectorXd gain(m);
        for (int u = 0; u < m; ++u) {
          users.col(u) << rng.Uniform(0, 2000), rng.Uniform(0, 2000);
          gain[u] = NetworkModel::ShadowingGain(rng.Normal(0.0, 8.0));
        }
        // Users right below a UAV (r = 0: atan(+inf)), next to it, and at the GBS (d = d_ref).
        users.col(0) = uavs.col(0).head<2>();
        if (m > 1) users.col(1) = uavs.col(n - 1).head<2>() + Eigen::Vector2d(1e-9, 0.0);
        if (m > 2) users.col(2) << 1000.0, 1000.0;
        model.Evaluate(uavs, users, gain, &s);
        RefSnapshot r;
        ReferenceEvaluate(model.params(), uavs, users, gain, &r);
        ExpectSame(s, r, m);
        if (::testing::Test::HasFailure()) return;
      }
    }
  }
}

// Users clustered under the UAVs and far from them (every branch of the atan's range reduction, LoS
// probabilities near 0 and 1, ties in the association when two UAVs share a position column).
TEST(NetworkReference, EvaluateEqualsTheUnoptimisedFormulationForClusteredUsers) {
  Rng rng(7);
  NetworkSnapshot s;
  const NetworkModel model(Params("urban"));
  for (int trial = 0; trial < 200; ++trial) {
    const int m = 1 + static_cast<int>(rng.UniformInt(160));
    Eigen::Matrix3Xd uavs(3, 4);
    uavs << 500, 1500, 500, 1500, 500, 500, 1500, 1500, 80 + trial % 41, 100, 120, 90;
    Eigen::Matrix2Xd users(2, m);
    for (int u = 0; u < m; ++u) {
      const int c = u % 5;
      const double cx = c < 4 ? uavs(0, c) : 1000.0, cy = c < 4 ? uavs(1, c) : 1000.0;
      const double spread = trial % 3 == 0 ? 5.0 : 300.0;
      users.col(u) << std::clamp(cx + spread * rng.Normal(), 0.0, 2000.0),
          std::clamp(cy + spread * rng.Normal(), 0.0, 2000.0);
    }
    const Eigen::VectorXd gain = Eigen::VectorXd::Ones(m);
    model.Evaluate(uavs, users, gain, &s);
    RefSnapshot r;
    ReferenceEvaluate(model.params(), uavs, users, gain, &r);
    ExpectSame(s, r, m);
    if (::testing::Test::HasFailure()) return;
  }
}

}  // namespace
}  // namespace scfl::env
