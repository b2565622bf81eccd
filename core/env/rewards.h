// The per-UAV raw reward vectors (paper eq. 16, SPEC 6) under the three reward schemes.
//
// Five components per UAV i, in this order: r_EE, r_Fair, r_Load, r_Cov, r_QoS. R_th is
// ChannelParams::rate_threshold_bps; rates are in bit/s here (the KPIs report Mbit/s).
//
//   local (SPEC 6, the first build):
//     r_EE   = served bits of UAV i per joule of (P_fly(V_i) + P_tx), in Mbit/J;
//     r_Fair = JFI of the rates of UAV i's users (0 when it serves none);
//     r_Load = J_load (shared);
//     r_Cov  = share of UAV i's users with R >= R_th (0 when it serves none);
//     r_QoS  = -max(0, R_th - min rate of UAV i's users) / R_th (-1 when it serves none).
//   team (SPEC 6; shared by every UAV, the network KPIs of SPEC 3, the same values as Kpis):
//     r_EE as local; r_Fair = J_rate; r_Load = J_load; r_Cov = P_cov;
//     r_QoS = -max(0, R_th - R_min) / R_th.
//   difference (SPEC 6, difference rewards of Wolpert and Tumer): r_EE as local; r_Load = J_load;
//     r_Fair = J_rate - J_rate_{-i};  r_Cov = P_cov - P_cov_{-i};
//     r_QoS  = (min(R_min, R_th) - min(R_min_{-i}, R_th)) / R_th,
//     where X_{-i} is the KPI of the network with UAV i removed: its users re-associate to the
//     strongest remaining node (ties: the lowest index; the GBS is never removed), its power leaves
//     every user's interference sum, the loads change accordingly and every rate is recomputed with
//     the new bandwidth shares B / M_k. A JFI with a zero denominator is 0 (SPEC 3).
//
// Load credit (env.reward.load_credit, SPEC 6), in every scheme: `shared` (the first build) gives
// every UAV r_Load = J_load; `difference` gives r_Load = J_load - J_load_{-i}, the same
// counterfactual as the difference scheme's (J_load_{-i} over the N remaining nodes), so a UAV is
// credited with what its own load adds to the balance and not with the others'.
//
// In every scheme the constraint penalties are subtracted (SPEC 6): penalty_boundary x (C1/C2
// violations of UAV i) from r_Cov and penalty_collision x (C3 violations of UAV i) from r_QoS.
//
// Cost: local and team O(N M); difference O(N M) as well: the snapshot keeps each user's serving
// and second-strongest node and its interference sum (NetworkModel::Evaluate), so each
// counterfactual only swaps the removed node's users to their second node and subtracts the
// removed node's power. No allocation once the buffers have the sizes of the episode (M and N
// fixed).
#ifndef SCFL_CORE_ENV_REWARDS_H_
#define SCFL_CORE_ENV_REWARDS_H_

#include <vector>

#include <Eigen/Core>

#include "core/env/network.h"

namespace scfl::env {

inline constexpr int kNumObjectives = 5;  // r_EE, r_Fair, r_Load, r_Cov, r_QoS
inline constexpr const char* kObjectiveNames[kNumObjectives] = {"ee", "fair", "load", "cov", "qos"};

// SPEC 6's reward schemes (config key env.reward.scheme: local | team | difference).
enum class RewardScheme { kLocal, kTeam, kDifference };

// "local", "team", "difference".
const char* RewardSchemeName(RewardScheme scheme);

// SPEC 6's load credit (config key env.reward.load_credit: shared | difference).
enum class LoadCredit { kShared, kDifference };

struct RewardParams {
  // The default is the scheme that learned best under SPEC 9's protocol (docs/learning.md:
  // difference beat local and team, paired, on 5 seeds); local and team stay selectable.
  RewardScheme scheme = RewardScheme::kDifference;
  Eigen::Matrix<double, kNumObjectives, 1> weights{0.2, 0.3, 0.8, 1.2, 0.8};  // w
  double penalty_boundary = 0.1;   // per C1/C2 violation, subtracted from r_Cov
  double penalty_collision = 0.5;  // per C3 violation, subtracted from r_QoS
  LoadCredit load_credit = LoadCredit::kShared;  // r_Load: J_load or J_load - J_load_{-i}
};

// The KPIs of the network with each UAV removed in turn (the X_{-i} of the difference scheme), from
// one evaluated snapshot: O(N M) for all N, no allocation once sized. Kpis fields as in
// NetworkModel::ComputeKpis (Mbit/s; jfi_load over the N remaining nodes).
class Counterfactuals {
 public:
  // Computes X_{-i} for i = 0..N-1 (UAV i is node i + 1). REQUIRES: s came from
  // NetworkModel::Evaluate with these channel parameters.
  void Compute(const NetworkSnapshot& s, const ChannelParams& channel);

  // X_{-i}, valid after Compute.
  const Kpis& without(int i) const { return kpis_[i]; }
  // R_min_{-i} in bit/s (the exact value, not via Mbit/s).
  double min_rate_bps(int i) const { return min_rate_bps_[i]; }

 private:
  std::vector<Kpis> kpis_;
  std::vector<double> min_rate_bps_;
  std::vector<int> loads_;           // N + 1: the loads of one counterfactual
  std::vector<int> moved_;           // N x (N+1): users UAV i hands to node k when removed
  Eigen::ArrayXd load_;              // per user: M_k of its node in one counterfactual
  // Per user, in one counterfactual: the received power of its node, the power that leaves its
  // interference sum, SINR_{-i}, 1 + SINR_{-i} (scratch) and the rate_{-i} in bit/s.
  Eigen::ArrayXd signal_mw_, minus_mw_, sinr_, one_plus_, value_;
};

// Computes the raw reward vectors of every UAV for one evaluated step.
class RewardModel {
 public:
  // power_w: N, P_fly(V_i) + P_tx per UAV; boundary_hits / collision_hits: N, this step's violations.
  // kpis: NetworkModel::ComputeKpis(s). Writes rewards (K x N, resized if needed) and
  // local_coverage (N): the share of UAV i's users with R >= R_th (0 when it serves none), i.e. the
  // local r_Cov before penalties, whatever the scheme (the observation's last entry).
  void Compute(const RewardParams& params, const ChannelParams& channel, const NetworkSnapshot& s,
               const Kpis& kpis, const Eigen::VectorXd& power_w, const std::vector<int>& boundary_hits,
               const std::vector<int>& collision_hits, Eigen::MatrixXd* rewards,
               Eigen::VectorXd* local_coverage);

  // The counterfactuals of the last Compute (filled only under the difference scheme).
  const Counterfactuals& counterfactuals() const { return counterfactuals_; }

 private:
  Counterfactuals counterfactuals_;
};

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_REWARDS_H_
