#include "core/env/deployment.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/env/energy.h"

namespace scfl::env {

absl::StatusOr<DeploymentResult> EvaluateDeployment(const Deployment& d, const SwarmConfig& config) {
  auto los = LosEnvironmentByName(d.environment);
  if (!los.ok()) return los.status();
  const int n = static_cast<int>(d.uavs.size());
  const int m = static_cast<int>(d.users.size());
  if (n == 0) return absl::InvalidArgumentError("uavs: at least one UAV is required");
  const Area& a = config.area;
  for (int i = 0; i < n; ++i) {
    const auto& q = d.uavs[i];
    if (!q.allFinite()) return absl::InvalidArgumentError(absl::StrCat("uavs[", i, "]: coordinates must be finite"));
    if (q.z() < config.h_min_m || q.z() > config.h_max_m)
      return absl::InvalidArgumentError(absl::StrFormat(
          "uavs[%d]: altitude %g m breaks C1 (must be in [%g, %g] m)", i, q.z(), config.h_min_m, config.h_max_m));
    if (q.x() < a.x_min || q.x() > a.x_max || q.y() < a.y_min || q.y() > a.y_max)
      return absl::InvalidArgumentError(absl::StrFormat(
          "uavs[%d]: position (%g, %g) breaks C2 (outside [%g, %g] x [%g, %g] m)", i, q.x(), q.y(), a.x_min,
          a.x_max, a.y_min, a.y_max));
    for (int j = 0; j < i; ++j) {
      const double dist = (q - d.uavs[j]).norm();
      if (dist < config.d_min_m)
        return absl::InvalidArgumentError(absl::StrFormat(
            "uavs[%d] and uavs[%d]: distance %g m breaks C3 (minimum %g m)", j, i, dist, config.d_min_m));
    }
  }
  for (int u = 0; u < m; ++u) {
    const auto& p = d.users[u];
    if (!p.allFinite()) return absl::InvalidArgumentError(absl::StrCat("users[", u, "]: coordinates must be finite"));
    if (p.x() < a.x_min || p.x() > a.x_max || p.y() < a.y_min || p.y() > a.y_max)
      return absl::InvalidArgumentError(absl::StrFormat(
          "users[%d]: position (%g, %g) is outside the service area [%g, %g] x [%g, %g] m", u, p.x(), p.y(),
          a.x_min, a.x_max, a.y_min, a.y_max));
  }
  if (!d.shadowing_db.empty() && static_cast<int>(d.shadowing_db.size()) != m)
    return absl::InvalidArgumentError(absl::StrCat("shadowing_db: has ", d.shadowing_db.size(),
                                                   " values for ", m, " users"));
  if (!d.uav_speeds_mps.empty() && static_cast<int>(d.uav_speeds_mps.size()) != n)
    return absl::InvalidArgumentError(absl::StrCat("uav_speeds_mps: has ", d.uav_speeds_mps.size(),
                                                   " values for ", n, " UAVs"));
  for (size_t u = 0; u < d.shadowing_db.size(); ++u)
    if (!std::isfinite(d.shadowing_db[u]))
      return absl::InvalidArgumentError(absl::StrCat("shadowing_db[", u, "]: must be finite"));
  for (size_t i = 0; i < d.uav_speeds_mps.size(); ++i)
    if (!std::isfinite(d.uav_speeds_mps[i]) || d.uav_speeds_mps[i] < 0)
      return absl::InvalidArgumentError(absl::StrCat("uav_speeds_mps[", i, "]: must be finite and >= 0"));

  NetworkParams params;
  params.channel = config.channel;
  params.los = *los;
  params.gbs_position = config.gbs_position;
  const NetworkModel model(params);
  Eigen::Matrix3Xd uavs(3, n);
  for (int i = 0; i < n; ++i) uavs.col(i) = d.uavs[i];
  Eigen::Matrix2Xd users(2, m);
  Eigen::VectorXd shadow(m);
  for (int u = 0; u < m; ++u) {
    users.col(u) = d.users[u];
    shadow[u] = NetworkModel::ShadowingGain(d.shadowing_db.empty() ? 0.0 : d.shadowing_db[u]);
  }
  NetworkSnapshot snap;
  model.Evaluate(uavs, users, shadow, &snap);

  DeploymentResult r;
  r.users.resize(m);
  for (int u = 0; u < m; ++u) {
    r.users[u].serving = snap.serving[u];
    r.users[u].sinr_db = 10.0 * std::log10(snap.sinr[u]);
    r.users[u].rate_mbps = snap.rate_bps[u] / 1e6;
  }
  r.loads = snap.loads;
  r.propulsion_w.resize(n);
  for (int i = 0; i < n; ++i)
    r.propulsion_w[i] = PropulsionPowerW(d.uav_speeds_mps.empty() ? 0.0 : d.uav_speeds_mps[i], config.propulsion);
  r.metrics = model.ComputeKpis(snap);
  return r;
}

}  // namespace scfl::env
