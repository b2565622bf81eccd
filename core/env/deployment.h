// Evaluation of one frozen deployment (SPEC 7): the domain behind `scfl evaluate` and the
// EnvService's evaluate call.
#ifndef SCFL_CORE_ENV_DEPLOYMENT_H_
#define SCFL_CORE_ENV_DEPLOYMENT_H_

#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "core/env/network.h"
#include "core/env/swarm_env.h"

namespace scfl::env {

struct Deployment {
  std::string environment = "urban";      // Al-Hourani environment of the UAV links
  std::vector<Eigen::Vector3d> uavs;      // (x, y, h), metres
  std::vector<Eigen::Vector2d> users;     // (x, y), metres, height 0
  std::vector<double> shadowing_db;       // one per user; empty = all 0
  std::vector<double> uav_speeds_mps;     // one per UAV; empty = all 0
};

struct UserResult {
  int serving = 0;       // node k (0 = GBS)
  double sinr_db = 0.0;
  double rate_mbps = 0.0;
};

struct DeploymentResult {
  std::vector<UserResult> users;
  std::vector<int> loads;            // M_0 .. M_N
  std::vector<double> propulsion_w;  // P_fly(V) per UAV
  Kpis metrics;
};

// Validates (at least one UAV; C1-C3 for every UAV; every user inside D; list lengths; finite values,
// speeds >= 0) and evaluates the deployment with the geometry, channel and propulsion constants of
// `config`. Returns InvalidArgument with a one-line message naming the problem.
absl::StatusOr<DeploymentResult> EvaluateDeployment(const Deployment& d, const SwarmConfig& config);

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_DEPLOYMENT_H_
