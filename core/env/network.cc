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

namespace {
namespace ei = Eigen::internal;
}  // namespace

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
  out->serving_mw.resize(m);
  out->interference_mw.resize(m);
  out->second_mw.resize(m);
  out->second.resize(m);
  out->loads.assign(nodes, 0);
  out->noise_mw = noise_mw_;
  if (m == 0) return;
  // Node by node over all users, as arrays (vectorised exp/log/atan), then the association over
  // packets of users; the temporaries live in out->scratch. (Fusing the node's statements into one
  // pass over packets of users, with the same bits, measured 3 % slower: the exp, log, sqrt and
  // divisions bound it, not the passes.)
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
  // Association (largest rx, ties: the lowest index), the total and the interference summed in node
  // order (directly, not total - best, which cancels when it is tiny), the second node. Exact
  // operations only (+, compare, one division), so packets and scalars agree.
  const double* rx = out->rx_mw.data();  // column-major: rx[k * m + u]
  const int packet_end = m - m % kPacketSize;
  const Packet noise = ei::pset1<Packet>(noise_mw_);
  alignas(64) double best_k_buf[kPacketSize], second_k_buf[kPacketSize];
  for (int u = 0; u < packet_end; u += kPacketSize) {
    Packet best = ei::ploadu<Packet>(rx + u), total = best, best_k = ei::pzero(best);
    for (int k = 1; k < nodes; ++k) {
      const Packet p = ei::ploadu<Packet>(rx + static_cast<size_t>(k) * m + u);
      total = ei::padd(total, p);
      const Packet above = ei::pcmp_lt(best, p);  // strict: ties go to the lowest index
      best = ei::pselect(above, p, best);
      best_k = ei::pselect(above, ei::pset1<Packet>(k), best_k);
    }
    Packet interference = ei::pzero(best), second_p = ei::pset1<Packet>(-std::numeric_limits<double>::infinity());
    Packet second_k = ei::pset1<Packet>(-1.0);
    for (int k = 0; k < nodes; ++k) {
      const Packet p = ei::ploadu<Packet>(rx + static_cast<size_t>(k) * m + u);
      const Packet serving = ei::pcmp_eq(best_k, ei::pset1<Packet>(k));
      interference = ei::padd(interference, ei::pandnot(p, serving));  // + p, or + 0 for the server
      const Packet above = ei::pandnot(ei::pcmp_lt(second_p, p), serving);
      second_p = ei::pselect(above, p, second_p);
      second_k = ei::pselect(above, ei::pset1<Packet>(k), second_k);
    }
    ei::pstoreu(out->total_mw.data() + u, total);
    ei::pstoreu(out->serving_mw.data() + u, best);
    ei::pstoreu(out->interference_mw.data() + u, interference);
    ei::pstoreu(out->second_mw.data() + u, second_p);
    ei::pstoreu(out->sinr.data() + u, ei::pdiv(best, ei::padd(noise, interference)));  // eq. 4
    ei::pstore(best_k_buf, best_k);
    ei::pstore(second_k_buf, second_k);
    for (int j = 0; j < kPacketSize; ++j) {
      out->serving[u + j] = static_cast<int>(best_k_buf[j]);
      out->second[u + j] = static_cast<int>(second_k_buf[j]);
    }
  }
  for (int u = packet_end; u < m; ++u) {
    double best = rx[u], total = best;
    int best_k = 0;
    for (int k = 1; k < nodes; ++k) {
      const double p = rx[static_cast<size_t>(k) * m + u];
      total += p;
      if (p > best) {
        best = p;
        best_k = k;
      }
    }
    double interference = 0.0, second_p = -std::numeric_limits<double>::infinity();
    int second = -1;
    for (int k = 0; k < nodes; ++k) {
      if (k == best_k) continue;
      const double p = rx[static_cast<size_t>(k) * m + u];
      interference += p;
      if (p > second_p) {
        second_p = p;
        second = k;
      }
    }
    out->total_mw[u] = total;
    out->serving[u] = best_k;
    out->serving_mw[u] = best;
    out->interference_mw[u] = interference;
    out->second_mw[u] = second_p;
    out->second[u] = second;
    out->sinr[u] = best / (noise_mw_ + interference);  // eq. 4
  }
  for (int u = 0; u < m; ++u) ++out->loads[out->serving[u]];
  // R_u = (B / M_k) log2(1 + SINR_u): log1p (not vectorised by Eigen for double: std::log1p) times
  // B / ln 2, then the equal share.
  const double bits_per_hz = c.bandwidth_hz / std::log(2.0);
  for (int u = 0; u < m; ++u) {
    double r = std::log1p(out->sinr[u]) * bits_per_hz;
    Materialise(r);
    out->rate_bps[u] = r / out->loads[out->serving[u]];
  }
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
