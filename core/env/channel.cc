#include "core/env/channel.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace scfl::env {

absl::StatusOr<LosEnvironment> LosEnvironmentByName(std::string_view name) {
  static const std::array<LosEnvironment, 4> kEnvironments = {{
      {"suburban", 4.88, 0.43, 0.1, 21.0},
      {"urban", 9.61, 0.16, 1.0, 20.0},
      {"dense_urban", 12.08, 0.11, 1.6, 23.0},
      {"highrise", 27.23, 0.08, 2.3, 34.0},
  }};
  for (const auto& e : kEnvironments) {
    if (e.name == name) return e;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown environment \"", std::string(name), "\" (expected suburban, urban, dense_urban or highrise)"));
}

double FsplDb(double distance_m, double carrier_hz) {
  return 20.0 * std::log10(4.0 * kPi * carrier_hz * distance_m / kSpeedOfLight);
}

double LosProbability(double elevation_deg, const LosEnvironment& env) {
  return 1.0 / (1.0 + env.a * std::exp(-env.b * (elevation_deg - env.a)));  // eq. 2
}

double UavPathLossDb(double horizontal_m, double height_m, const LosEnvironment& env,
                     double carrier_hz) {
  const double d = std::hypot(horizontal_m, height_m);
  const double psi = std::atan2(height_m, horizontal_m) * 180.0 / kPi;
  const double p_los = LosProbability(psi, env);
  const double fspl = FsplDb(d, carrier_hz);
  return p_los * (fspl + env.eta_los_db) + (1.0 - p_los) * (fspl + env.eta_nlos_db);  // eq. 3
}

double GbsPathLossDb(double distance_m, double shadowing_db, const ChannelParams& p) {
  const double d = std::max(distance_m, p.gbs_d_ref_m);
  return FsplDb(p.gbs_d_ref_m, p.carrier_hz) + 10.0 * p.gbs_kappa * std::log10(d / p.gbs_d_ref_m) +
         shadowing_db;  // eq. 1
}

double NoiseDbm(const ChannelParams& p) {
  return p.noise_dbm_per_hz + 10.0 * std::log10(p.bandwidth_hz) + p.noise_figure_db;
}

}  // namespace scfl::env
