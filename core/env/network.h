// Association, SINR, rates and KPIs of the aerial-ground downlink (paper III-B and VI-A, SPEC 2-3).
//
// Node index k = 0 is the GBS, k = 1..N the UAVs, everywhere. Every node shares the band and always
// transmits (full-buffer interference). A user is served by the node of largest received power (ties:
// lowest index); its SINR counts every other node as interference (eq. 4); its rate is the equal share
// of the serving node's bandwidth, R_u = (B / M_k) log2(1 + SINR_u) (SPEC 2).
#ifndef SCFL_CORE_ENV_NETWORK_H_
#define SCFL_CORE_ENV_NETWORK_H_

#include <vector>

#include <Eigen/Core>

#include "core/env/channel.h"
#include "core/env/vector_math.h"

namespace scfl::env {

struct NetworkParams {
  ChannelParams channel;
  LosEnvironment los;                       // environment of the UAV links
  Eigen::Vector3d gbs_position{1000.0, 1000.0, 25.0};
};

// The five network KPIs (SPEC 3, paper eqs. 19-23).
struct Kpis {
  double throughput_mbps = 0.0;  // C_total = sum_u R_u
  double jfi_rate = 0.0;         // (sum R)^2 / (M sum R^2)
  double coverage = 0.0;         // share of users with R_u >= R_th
  double min_qos_mbps = 0.0;     // min_u R_u (0 when there are no users)
  double jfi_load = 0.0;         // (sum M_k)^2 / ((N+1) sum M_k^2)

  Kpis& operator+=(const Kpis& o);
  Kpis& operator/=(double s);
};

// Everything one evaluation of the network produces. Buffers are reused between calls: evaluating
// into the same snapshot again with as many users allocates nothing.
struct NetworkSnapshot {
  Eigen::MatrixXd rx_mw;       // M x (N+1): received power P_k G_k 10^(-L/10) at user u from node k, mW
  Eigen::VectorXd total_mw;    // per user: sum over nodes of rx_mw
  std::vector<int> serving;    // per user: serving node k
  Eigen::VectorXd sinr;        // per user, linear
  Eigen::VectorXd rate_bps;    // per user
  std::vector<int> loads;      // per node: M_k
  double noise_mw = 0.0;
  // Per user, for the counterfactuals of the difference rewards (core/env/rewards.h): the rx of its
  // serving node, its interference (the rx of every other node summed in node order, the SINR's
  // denominator less the noise), its second node (the strongest other than the serving one, ties:
  // the lowest index; -1 with no other node) and that node's rx (-inf with no other node).
  Eigen::VectorXd serving_mw, interference_mw, second_mw;
  std::vector<int> second;
  // Evaluate's per-user temporaries (not results): kept here so that they are not reallocated.
  struct Scratch {
    Eigen::ArrayXd ux, uy, d2, r2, psi, p_los, excess_db;
    AtanScratch atan;
  } scratch;
};

// Jain's fairness index of x; 0 when the denominator is 0 (SPEC 3).
double Jfi(const double* x, int n);

class NetworkModel {
 public:
  explicit NetworkModel(const NetworkParams& params);

  const NetworkParams& params() const { return params_; }

  // Linear GBS shadowing factor 10^(-chi/10) for a shadowing draw chi in dB.
  static double ShadowingGain(double shadowing_db) { return std::pow(10.0, -shadowing_db / 10.0); }

  // Evaluates association, SINR and rates. uavs: 3 x N positions (x, y, h); users: 2 x M (height 0);
  // shadowing_gain: M linear GBS shadowing factors (ShadowingGain). Resizes *out as needed.
  void Evaluate(const Eigen::Matrix3Xd& uavs, const Eigen::Matrix2Xd& users,
                const Eigen::VectorXd& shadowing_gain, NetworkSnapshot* out) const;

  // KPIs of a snapshot.
  Kpis ComputeKpis(const NetworkSnapshot& s) const;

  // Received power in mW at a user from a UAV at horizontal distance r and height h (linear form of
  // eq. 3 + eq. 5: identical to P_UAV + G_UAV - L in dBm).
  double UavRxMw(double horizontal_m, double height_m) const;
  // Received power in mW at a user from the GBS at 3D distance d with linear shadowing gain.
  double GbsRxMw(double distance_m, double shadowing_gain) const;

 private:
  NetworkParams params_;
  double uav_scale_mw_;   // P_UAV G_UAV (c / 4 pi f)^2
  double gbs_scale_mw_;   // P_GBS G_GBS 10^(-FSPL(d_ref)/10)
  double noise_mw_;
};

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_NETWORK_H_
