// Static K-means placement, the non-learning baseline of the paper (Section VI, "SKM"; SPEC 8): at each
// episode reset the N UAV targets are the k-means++/Lloyd centroids (k = N) of the user positions, at a
// fixed altitude (100 m), clipped into the service area. Each UAV is matched to a distinct target and
// then flies there with the environment's discrete actions and hovers.
//
// Everything here is a pure function of its arguments (randomness only through the caller's Rng).
// Typical use at an episode reset:
//   targets = PlaceUavs(users, N, 100.0, area, rng);
//   target_of_uav = MatchUavsToTargets(positions, *targets);
// and at every step: actions = StaticKMeansActions(positions, *targets, *target_of_uav, steps).
#ifndef SCFL_CORE_BASELINES_PLACEMENT_H_
#define SCFL_CORE_BASELINES_PLACEMENT_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/baselines/kmeans.h"
#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include <Eigen/Core>

namespace scfl::baselines {

// The discrete UAV actions, in the environment's order (SPEC 5).
enum UavAction : int {
  kHover = 0,
  kPlusX = 1,
  kMinusX = 2,
  kPlusY = 3,
  kMinusY = 4,
  kPlusH = 5,
  kMinusH = 6,
};
inline constexpr int kNumUavActions = 7;
static_assert(kNumUavActions == env::kNumActions, "the env's action set changed");

// The box the UAVs may occupy (SPEC 1: area D and the altitude range, constraints C1 and C2).
struct AreaBounds {
  double x_min = 0.0, x_max = 2000.0;  // m
  double y_min = 0.0, y_max = 2000.0;  // m
  double h_min = 80.0, h_max = 120.0;  // m
};

// The displacement of one move (SPEC 5).
struct MoveSteps {
  double horizontal = 10.0;  // m per +-x / +-y action
  double vertical = 5.0;     // m per +-h action
};

// Returns the UAV box of an environment config (area D and [h_min, h_max]).
AreaBounds BoundsOf(const env::SwarmConfig& config);
// Returns the move sizes of an environment config.
MoveSteps StepsOf(const env::SwarmConfig& config);

// Returns the 3 x num_uavs hover targets: column j = (c_j clipped into [x_min, x_max] x [y_min, y_max],
// altitude clipped into [h_min, h_max]) for the k-means centroids c_j (k = num_uavs) of the users'
// horizontal positions (2 x M). The column order is the clustering's, not matched to any UAV.
// InvalidArgument if users is not 2 x M with M >= num_uavs >= 1, the bounds are empty, or KMeans fails.
absl::StatusOr<Eigen::MatrixXd> PlaceUavs(const Eigen::MatrixXd& users, int num_uavs, double altitude,
                                     const AreaBounds& area, Rng& rng,
                                     const KMeansOptions& options = {});

// Returns target_of_uav (size N): UAV i (column i of positions, 3 x N) flies to column target_of_uav[i]
// of targets (3 x N), a permutation. For N <= 8 it minimises the total 3-D distance over all N!
// permutations (ties: the lexicographically first); for larger N it is greedy (repeatedly the closest
// free UAV-target pair). InvalidArgument unless both are 3 x N with N >= 1 and finite.
absl::StatusOr<std::vector<int>> MatchUavsToTargets(const Eigen::MatrixXd& positions,
                                                    const Eigen::MatrixXd& targets);

// Returns the action that moves a UAV at `position` (x, y, h) toward `target`: along the axis with the
// largest absolute error in metres among the axes whose error exceeds half a step (ties: x, y, h), or
// kHover when every axis is within half a step.
// REQUIRES: position and target have 3 entries; steps are positive.
int MoveTowardTarget(const Eigen::Ref<const Eigen::VectorXd>& position,
                     const Eigen::Ref<const Eigen::VectorXd>& target, const MoveSteps& steps = {});

// Returns one MoveTowardTarget action per UAV: UAV i at positions.col(i) toward
// targets.col(target_of_uav[i]).
// REQUIRES: positions and targets are 3 x N, target_of_uav has N entries in [0, N).
std::vector<int> StaticKMeansActions(const Eigen::MatrixXd& positions, const Eigen::MatrixXd& targets,
                                     const std::vector<int>& target_of_uav,
                                     const MoveSteps& steps = {});

// Returns the static K-means deployment (SPEC 8, `static_kmeans`: "deploying UAVs at user cluster
// centroids"), 3 x N: the targets of PlaceUavs for the users at `altitude`, matched to the UAVs'
// current positions by MatchUavsToTargets, column i for UAV i. Centroids always lie inside D and
// C1 (clipped); if one comes closer than d_min (C3) to an earlier UAV's, it is moved by d_min in
// altitude (up, else down, within C1), else along +x / -x, until C3 holds, so the result always
// satisfies C1-C3 (SwarmEnv::SetUavPositions accepts it). Errors: those of PlaceUavs and
// MatchUavsToTargets; FailedPrecondition if no C3-safe position was found (a swarm too dense for
// the area).
absl::StatusOr<Eigen::MatrixXd> CentroidDeployment(const env::SwarmConfig& config,
                                              const Eigen::MatrixXd& uav_positions,
                                              const Eigen::MatrixXd& users, double altitude,
                                              Rng& rng);

// What a K-means method does in one episode: every UAV flies to targets.col(target_of_uav[i]),
// then hovers (StaticKMeansActions).
struct KmeansPlan {
  Eigen::MatrixXd targets;              // 3 x N
  std::vector<int> target_of_uav;  // N, a permutation
};

// Returns the episode's plan from the UAVs' positions (3 x N) and the users' (2 x M) at its start:
// when `placed` (the swarm was put at its centroids by CentroidDeployment, static_kmeans) the
// targets are the UAVs' own positions, so they hover (no draw from rng); else the PlaceUavs
// centroids at `altitude`, matched by MatchUavsToTargets (kmeans_flying). Errors: theirs.
absl::StatusOr<KmeansPlan> PlanKmeans(const env::SwarmConfig& config,
                                      const Eigen::MatrixXd& uav_positions, const Eigen::MatrixXd& users,
                                      double altitude, bool placed, Rng& rng);

}  // namespace scfl::baselines

#endif  // SCFL_CORE_BASELINES_PLACEMENT_H_
