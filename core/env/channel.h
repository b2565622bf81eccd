// Channel model of the aerial-ground network (paper Section III-B, SPEC 2).
//
// UAV -> user: Al-Hourani probabilistic LoS, with the path loss averaged in dB (eq. 3):
//   L = P_LoS (FSPL(d) + eta_LoS) + P_NLoS (FSPL(d) + eta_NLoS),
//   P_LoS = 1 / (1 + a exp(-b (psi - a))), psi = atan2(h, r) in degrees.
// GBS -> user: log-distance path loss with quasi-static log-normal shadowing (eq. 1):
//   L = FSPL(d_ref) + 10 kappa log10(max(d, d_ref) / d_ref) + chi_sh.
#ifndef SCFL_CORE_ENV_CHANNEL_H_
#define SCFL_CORE_ENV_CHANNEL_H_

#include <string>
#include <string_view>

#include "absl/status/statusor.h"

namespace scfl::env {

inline constexpr double kSpeedOfLight = 299792458.0;  // m/s
inline constexpr double kPi = 3.14159265358979323846;

// Al-Hourani environment constants (SPEC 2).
struct LosEnvironment {
  std::string name;
  double a = 0.0;           // S-curve parameter a
  double b = 0.0;           // S-curve parameter b
  double eta_los_db = 0.0;  // excess loss on LoS links, dB
  double eta_nlos_db = 0.0; // excess loss on NLoS links, dB
};

// The four named environments: "suburban", "urban", "dense_urban", "highrise".
// Returns InvalidArgument naming the unknown environment and listing the valid ones.
absl::StatusOr<LosEnvironment> LosEnvironmentByName(std::string_view name);

struct ChannelParams {
  double carrier_hz = 2e9;          // f_c
  double bandwidth_hz = 20e6;       // B
  double noise_dbm_per_hz = -174.0; // N_0
  double noise_figure_db = 0.0;     // NF
  double uav_tx_dbm = 23.0;         // P_UAV
  double gbs_tx_dbm = 43.0;         // P_GBS
  double uav_gain_dbi = 2.0;        // G_UAV
  double gbs_gain_dbi = 15.0;       // G_GBS
  double gbs_kappa = 3.5;           // path-loss exponent kappa
  double gbs_d_ref_m = 1.0;         // d_ref
  double shadowing_sigma_db = 8.0;  // sigma_sh
  double rate_threshold_bps = 1e6;  // R_th
};

// Free-space path loss 20 log10(4 pi f d / c), dB. 38.4684 dB at 1 m and 2 GHz.
double FsplDb(double distance_m, double carrier_hz);

// P_LoS(psi) for elevation psi in degrees (eq. 2).
double LosProbability(double elevation_deg, const LosEnvironment& env);

// Mean UAV->user path loss in dB (eq. 3) for altitude difference h and horizontal distance r.
double UavPathLossDb(double horizontal_m, double height_m, const LosEnvironment& env,
                     double carrier_hz);

// GBS->user path loss in dB (eq. 1) at 3D distance d, shadowing chi_sh in dB.
double GbsPathLossDb(double distance_m, double shadowing_db, const ChannelParams& p);

// Noise power sigma^2 = N_0 + 10 log10(B) + NF, dBm.
double NoiseDbm(const ChannelParams& p);

inline double DbmToMw(double dbm);
inline double MwToDbm(double mw);

}  // namespace scfl::env

#include <cmath>
namespace scfl::env {
inline double DbmToMw(double dbm) { return std::pow(10.0, dbm / 10.0); }
inline double MwToDbm(double mw) { return 10.0 * std::log10(mw); }
}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_CHANNEL_H_
