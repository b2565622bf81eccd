#include "core/env/network.h"

#include "core/env/vector_math.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace scfl::env {

Kpis& Kpis::operator+=(const Kpis& o) {
  throughput_mbps += o.throughput_mbps;
  jfi_rate += o.jfi_rate;
  coverage += o.coverage;
  min_qos_mbps += o.min_qos_mbps;
  jfi_load += o.jfi_load;
  return *this;
}

Kpis& Kpis::operator/=(double s) {
  throughput_mbps /= s;
  jfi_rate /= s;
  coverage /= s;
  min_qos_mbps /= s;
  jfi_load /= s;
  return *this;
}

double Jfi(const double* x, int n) {
  double sum = 0.0, sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    sum += x[i];
    sum_sq += x[i] * x[i];
  }
  const double denom = n * sum_sq;
  return denom > 0.0 ? sum * sum / denom : 0.0;
}

NetworkModel::NetworkModel(const NetworkParams& params) : params_(params) {
  const auto& c = params_.channel;
  const double lambda_over_4pi = kSpeedOfLight / (4.0 * kPi * c.carrier_hz);
  uav_scale_mw_ = DbmToMw(c.uav_tx_dbm + c.uav_gain_dbi) * lambda_over_4pi * lambda_over_4pi;
  gbs_scale_mw_ = DbmToMw(c.gbs_tx_dbm + c.gbs_gain_dbi - FsplDb(c.gbs_d_ref_m, c.carrier_hz));
  noise_mw_ = DbmToMw(NoiseDbm(c));
}

double NetworkModel::UavRxMw(double r, double h) const {
  const auto& e = params_.los;
  const double d2 = r * r + h * h;
  const double psi = std::atan2(h, r) * (180.0 / kPi);
  const double p_los = 1.0 / (1.0 + e.a * std::exp(-e.b * (psi - e.a)));  // eq. 2
  // 10^(-(P_LoS eta_LoS + P_NLoS eta_NLoS)/10): the excess loss of eq. 3 in linear form.
  const double excess_db = e.eta_nlos_db + p_los * (e.eta_los_db - e.eta_nlos_db);
  constexpr double kLn10Over10 = 0.23025850929940458;
  return uav_scale_mw_ / d2 * std::exp(-kLn10Over10 * excess_db);
}

double NetworkModel::GbsRxMw(double d, double shadowing_gain) const {
  const double ratio = std::max(d, params_.channel.gbs_d_ref_m) / params_.channel.gbs_d_ref_m;
  return gbs_scale_mw_ * std::pow(ratio, -params_.channel.gbs_kappa) * shadowing_gain;  // eq. 1
}

void NetworkModel::Evaluate(const Eigen::Matrix3Xd& uavs, const Eigen::Matrix2Xd& users,
                            const Eigen::VectorXd& shadowing_gain, NetworkSnapshot* out) const {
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
  // Node by node over all users, as arrays (vectorised exp/log/atan), then user by user; the
  // temporaries live in out->scratch.
  NetworkSnapshot::Scratch& w = out->scratch;
  w.ux = users.row(0).transpose().array();
  w.uy = users.row(1).transpose().array();
  const Eigen::ArrayXd& ux = w.ux;
  const Eigen::ArrayXd& uy = w.uy;
  const auto& c = params_.channel;
  const Eigen::Vector3d& g = params_.gbs_position;
  {
    w.d2 = ((ux - g.x()).square() + (uy - g.y()).square() + g.z() * g.z())
               .max(c.gbs_d_ref_m * c.gbs_d_ref_m) / (c.gbs_d_ref_m * c.gbs_d_ref_m);
    // (d / d_ref)^(-kappa) = exp(-kappa/2 ln (d/d_ref)^2)  (eq. 1)
    out->rx_mw.col(0) = gbs_scale_mw_ * (-0.5 * c.gbs_kappa * w.d2.log()).exp() * shadowing_gain.array();
  }
  const auto& e = params_.los;
  constexpr double kLn10Over10 = 0.23025850929940458;
  constexpr double kRadToDeg = 180.0 / kPi;
  for (int i = 0; i < n; ++i) {
    const double h = uavs(2, i);
    w.r2 = (ux - uavs(0, i)).square() + (uy - uavs(1, i)).square();
    AtanNonNegative(h / w.r2.sqrt(), &w.atan, &w.psi);                        // atan2(h, r)
    w.psi *= kRadToDeg;
    w.p_los = 1.0 / (1.0 + e.a * (-e.b * (w.psi - e.a)).exp());                    // eq. 2
    w.excess_db = e.eta_nlos_db + w.p_los * (e.eta_los_db - e.eta_nlos_db);       // eq. 3
    out->rx_mw.col(i + 1) = uav_scale_mw_ / (w.r2 + h * h) * (-kLn10Over10 * w.excess_db).exp();
  }
  for (int u = 0; u < m; ++u) {
    double best = out->rx_mw(u, 0), total = best;
    int best_k = 0;
    for (int k = 1; k < nodes; ++k) {
      const double p = out->rx_mw(u, k);
      total += p;
      if (p > best) {  // strict: ties go to the lowest index
        best = p;
        best_k = k;
      }
    }
    // Interference summed directly (not total - best, which cancels when it is tiny).
    double interference = 0.0;
    for (int k = 0; k < nodes; ++k)
      if (k != best_k) interference += out->rx_mw(u, k);
    out->total_mw[u] = total;
    out->serving[u] = best_k;
    out->sinr[u] = best / (noise_mw_ + interference);  // eq. 4
    ++out->loads[best_k];
  }
  out->rate_bps = out->sinr.array().log1p() * (c.bandwidth_hz / std::log(2.0));
  for (int u = 0; u < m; ++u) out->rate_bps[u] /= out->loads[out->serving[u]];  // equal share
}

Kpis NetworkModel::ComputeKpis(const NetworkSnapshot& s) const {
  Kpis k;
  const int m = static_cast<int>(s.rate_bps.size());
  if (m > 0) {
    double sum = 0.0, sum_sq = 0.0, min_rate = std::numeric_limits<double>::infinity();
    int covered = 0;
    for (int u = 0; u < m; ++u) {
      const double r = s.rate_bps[u];
      sum += r;
      sum_sq += r * r;
      min_rate = std::min(min_rate, r);
      covered += r >= params_.channel.rate_threshold_bps;
    }
    k.throughput_mbps = sum / 1e6;                                // C_total
    k.jfi_rate = sum_sq > 0.0 ? sum * sum / (m * sum_sq) : 0.0;  // J_rate
    k.coverage = static_cast<double>(covered) / m;                // P_cov
    k.min_qos_mbps = min_rate / 1e6;                              // R_min
  }
  double load_sum = 0.0, load_sq = 0.0;
  for (int l : s.loads) {
    load_sum += l;
    load_sq += static_cast<double>(l) * l;
  }
  const double denom = static_cast<double>(s.loads.size()) * load_sq;
  k.jfi_load = denom > 0.0 ? load_sum * load_sum / denom : 0.0;  // J_load
  return k;
}

}  // namespace scfl::env
