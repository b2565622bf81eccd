#include "core/env/rewards.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/env/vector_math.h"

namespace scfl::env {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Load fairness (sum M_k)^2 / (n sum M_k^2) over the nodes k != skip (SPEC 3; 0 for a zero
// denominator).
double LoadJfi(const std::vector<int>& loads, int skip) {
  double sum = 0.0, sum_sq = 0.0;
  int nodes = 0;
  for (int k = 0; k < static_cast<int>(loads.size()); ++k) {
    if (k == skip) continue;
    sum += loads[k];
    sum_sq += static_cast<double>(loads[k]) * loads[k];
    ++nodes;
  }
  const double denom = nodes * sum_sq;
  return denom > 0.0 ? sum * sum / denom : 0.0;
}

}  // namespace

const char* RewardSchemeName(RewardScheme scheme) {
  switch (scheme) {
    case RewardScheme::kLocal:
      return "local";
    case RewardScheme::kTeam:
      return "team";
    case RewardScheme::kDifference:
      return "difference";
  }
  return "?";
}

void Counterfactuals::Compute(const NetworkSnapshot& s, const ChannelParams& channel) {
  const int n = static_cast<int>(s.loads.size()) - 1;
  const int m = static_cast<int>(s.rate_bps.size());
  kpis_.resize(n);
  min_rate_bps_.resize(n);
  loads_.resize(n + 1);
  moved_.assign(static_cast<size_t>(n) * (n + 1), 0);  // no allocation once sized
  if (m == 0) {
    for (int i = 0; i < n; ++i) {
      kpis_[i] = Kpis{};
      kpis_[i].jfi_load = LoadJfi(s.loads, i + 1);
      min_rate_bps_[i] = 0.0;
    }
    return;
  }
  load_.resize(m);
  one_plus_.resize(m);
  signal_mw_.resize(m);
  minus_mw_.resize(m);
  sinr_.resize(m);
  value_.resize(m);
  const double* rx = s.rx_mw.data();  // column-major M x (N+1): rx[k * m + u]
  // Each user's serving rx, interference (summed directly in node order) and second-strongest node
  // (ties: the lowest index) come with the snapshot (NetworkModel::Evaluate); count how many users
  // each UAV hands to each other node when it is removed.
  for (int u = 0; u < m; ++u) {
    const int best = s.serving[u];
    if (best > 0) ++moved_[(best - 1) * (n + 1) + s.second[u]];
  }
  const double* serving_mw = s.serving_mw.data();
  const double* second_mw = s.second_mw.data();
  const double bits_per_hz = channel.bandwidth_hz / std::log(2.0);  // as Evaluate: log1p * B / ln 2
  const double r_th = channel.rate_threshold_bps;
  for (int i = 0; i < n; ++i) {
    const int removed = i + 1;
    const double* rx_removed = rx + removed * m;
    // Loads without node `removed`: its users join their second node.
    for (int k = 0; k <= n; ++k) loads_[k] = s.loads[k] + moved_[i * (n + 1) + k];
    loads_[removed] = 0;
    // A user of the removed node is served by its second node, which no longer interferes; every
    // other user keeps its node and loses the removed node's power from its interference.
    for (int u = 0; u < m; ++u) {  // without branches: the removed node's users are scattered
      const bool moves = s.serving[u] == removed;
      signal_mw_[u] = moves ? second_mw[u] : serving_mw[u];
      minus_mw_[u] = moves ? second_mw[u] : rx_removed[u];
      load_[u] = loads_[moves ? s.second[u] : s.serving[u]];
    }
    // SINR_{-i}; the difference cannot go below 0 but for rounding, whose effect the noise floor
    // bounds.
    sinr_ = signal_mw_ / (s.noise_mw + (s.interference_mw.array() - minus_mw_).max(0.0));
    // R_u = (B / M_k) log2(1 + SINR_u), in the operation order of NetworkModel::Evaluate (with a
    // vectorised log1p).
    Log1pNonNegative(sinr_, &one_plus_, &value_);
    value_ = value_ * bits_per_hz / load_;
    Kpis& k = kpis_[i];
    const double sum = value_.sum();
    const double sum_sq = value_.square().sum();
    const double min_rate = value_.minCoeff();
    k.throughput_mbps = sum / 1e6;
    k.jfi_rate = sum_sq > 0.0 ? sum * sum / (m * sum_sq) : 0.0;
    k.coverage = static_cast<double>((value_ >= r_th).count()) / m;
    k.min_qos_mbps = min_rate / 1e6;
    k.jfi_load = LoadJfi(loads_, removed);
    min_rate_bps_[i] = min_rate;
  }
}

void RewardModel::Compute(const RewardParams& params, const ChannelParams& channel,
                          const NetworkSnapshot& s, const Kpis& kpis, const Eigen::VectorXd& power_w,
                          const std::vector<int>& boundary_hits, const std::vector<int>& collision_hits,
                          Eigen::MatrixXd* rewards, Eigen::VectorXd* local_coverage) {
  const int n = static_cast<int>(s.loads.size()) - 1;
  const int m = static_cast<int>(s.rate_bps.size());
  const double r_th = channel.rate_threshold_bps;
  rewards->resize(kNumObjectives, n);
  local_coverage->resize(n);
  const bool load_difference = params.load_credit == LoadCredit::kDifference;
  if (params.scheme == RewardScheme::kDifference || load_difference) {
    counterfactuals_.Compute(s, channel);
  }
  // R_min of the whole network in bit/s (0 without users, as Kpis::min_qos_mbps).
  double net_min_rate = m > 0 ? kInf : 0.0;
  if (params.scheme != RewardScheme::kLocal) {
    for (int u = 0; u < m; ++u) net_min_rate = std::min(net_min_rate, s.rate_bps[u]);
  }
  for (int i = 0; i < n; ++i) {
    const int k = i + 1;
    // UAV i's own users (the local scheme's statistics, and r_EE's served bits in every scheme).
    double sum = 0.0, sum_sq = 0.0, min_rate = kInf;
    int served = 0, covered = 0;
    for (int u = 0; u < m; ++u) {
      if (s.serving[u] != k) continue;
      const double r = s.rate_bps[u];
      sum += r;
      sum_sq += r * r;
      min_rate = std::min(min_rate, r);
      ++served;
      covered += r >= r_th;
    }
    const double cov_local = served > 0 ? static_cast<double>(covered) / served : 0.0;
    (*local_coverage)[i] = cov_local;
    auto r = rewards->col(i);
    r[0] = sum / 1e6 / power_w[i];  // r_EE, Mbit/J (every scheme)
    // r_Load = J_load, shared, or its difference (load_credit, every scheme).
    r[2] = load_difference ? kpis.jfi_load - counterfactuals_.without(i).jfi_load : kpis.jfi_load;
    switch (params.scheme) {
      case RewardScheme::kLocal:
        r[1] = (served > 0 && sum_sq > 0.0) ? sum * sum / (served * sum_sq) : 0.0;
        r[3] = cov_local;
        r[4] = served > 0 ? -std::max(0.0, r_th - min_rate) / r_th : -1.0;
        break;
      case RewardScheme::kTeam:
        r[1] = kpis.jfi_rate;
        r[3] = kpis.coverage;
        r[4] = -std::max(0.0, r_th - net_min_rate) / r_th;
        break;
      case RewardScheme::kDifference: {
        const Kpis& without = counterfactuals_.without(i);
        r[1] = kpis.jfi_rate - without.jfi_rate;
        r[3] = kpis.coverage - without.coverage;
        r[4] = (std::min(net_min_rate, r_th) - std::min(counterfactuals_.min_rate_bps(i), r_th)) / r_th;
        break;
      }
    }
    r[3] -= params.penalty_boundary * boundary_hits[i];
    r[4] -= params.penalty_collision * collision_hits[i];
  }
}

}  // namespace scfl::env
