#include "core/baselines/placement.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace scfl::baselines {
namespace {

using Matrix = Eigen::MatrixXd;
using Scalar = double;

constexpr int kMaxExhaustiveMatch = 8;  // 8! = 40320 permutations

}  // namespace

AreaBounds BoundsOf(const env::SwarmConfig& config) {
  return AreaBounds{.x_min = config.area.x_min,
                    .x_max = config.area.x_max,
                    .y_min = config.area.y_min,
                    .y_max = config.area.y_max,
                    .h_min = config.h_min_m,
                    .h_max = config.h_max_m};
}

MoveSteps StepsOf(const env::SwarmConfig& config) {
  return MoveSteps{.horizontal = config.move_horizontal_m, .vertical = config.move_vertical_m};
}

absl::StatusOr<Matrix> PlaceUavs(const Matrix& users, int num_uavs, Scalar altitude,
                                 const AreaBounds& area, Rng& rng, const KMeansOptions& options) {
  if (num_uavs < 1 || users.rows() != 2 || users.cols() < num_uavs) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "PlaceUavs: need users 2 x M with M >= num_uavs >= 1, got %d x %d and num_uavs = %d",
        users.rows(), users.cols(), num_uavs));
  }
  if (!(area.x_min <= area.x_max && area.y_min <= area.y_max && area.h_min <= area.h_max) ||
      !std::isfinite(altitude)) {
    return absl::InvalidArgumentError("PlaceUavs: empty area bounds or non-finite altitude");
  }
  absl::StatusOr<KMeansSummary> clusters = KMeans(users, num_uavs, rng, options);
  if (!clusters.ok()) return clusters.status();
  Matrix targets(3, num_uavs);
  for (int j = 0; j < num_uavs; ++j) {
    targets(0, j) = std::clamp(clusters->centroids(0, j), area.x_min, area.x_max);
    targets(1, j) = std::clamp(clusters->centroids(1, j), area.y_min, area.y_max);
    targets(2, j) = std::clamp(altitude, area.h_min, area.h_max);
  }
  return targets;
}

absl::StatusOr<std::vector<int>> MatchUavsToTargets(const Matrix& positions,
                                                    const Matrix& targets) {
  const Eigen::Index n = positions.cols();
  if (n < 1 || positions.rows() != 3 || targets.rows() != 3 || targets.cols() != n) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "MatchUavsToTargets: need positions and targets 3 x N, got %d x %d and %d x %d",
        positions.rows(), positions.cols(), targets.rows(), targets.cols()));
  }
  if (!positions.allFinite() || !targets.allFinite()) {
    return absl::InvalidArgumentError("MatchUavsToTargets: NaN or Inf in positions or targets");
  }
  // distance(i, j) = |p_i - t_j|.
  Matrix distance(n, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Eigen::Index j = 0; j < n; ++j) distance(i, j) = (positions.col(i) - targets.col(j)).norm();
  }

  std::vector<int> perm(n);
  std::iota(perm.begin(), perm.end(), 0);
  if (n <= kMaxExhaustiveMatch) {
    std::vector<int> best = perm;
    Scalar best_cost = std::numeric_limits<Scalar>::infinity();
    do {
      Scalar cost = 0.0;
      for (Eigen::Index i = 0; i < n; ++i) cost += distance(i, perm[i]);
      if (cost < best_cost) {
        best_cost = cost;
        best = perm;
      }
    } while (std::next_permutation(perm.begin(), perm.end()));
    return best;
  }

  // Greedy: the closest free (UAV, target) pair first; ties by UAV index, then target index.
  std::vector<int> target_of_uav(n, -1);
  std::vector<bool> taken(n, false);
  for (Eigen::Index round = 0; round < n; ++round) {
    Eigen::Index best_i = -1, best_j = -1;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (target_of_uav[i] >= 0) continue;
      for (Eigen::Index j = 0; j < n; ++j) {
        if (taken[j]) continue;
        if (best_i < 0 || distance(i, j) < distance(best_i, best_j)) {
          best_i = i;
          best_j = j;
        }
      }
    }
    target_of_uav[best_i] = static_cast<int>(best_j);
    taken[best_j] = true;
  }
  return target_of_uav;
}

int MoveTowardTarget(const Eigen::Ref<const Eigen::VectorXd>& position,
                     const Eigen::Ref<const Eigen::VectorXd>& target, const MoveSteps& steps) {
  const Scalar step[3] = {steps.horizontal, steps.horizontal, steps.vertical};
  constexpr int kPlus[3] = {kPlusX, kPlusY, kPlusH};
  constexpr int kMinus[3] = {kMinusX, kMinusY, kMinusH};
  int axis = -1;
  Scalar largest = 0.0;
  for (int a = 0; a < 3; ++a) {
    const Scalar error = std::abs(target(a) - position(a));
    if (error > 0.5 * step[a] && error > largest) {  // beyond half a step: worth a move
      largest = error;
      axis = a;
    }
  }
  if (axis < 0) return kHover;
  return target(axis) > position(axis) ? kPlus[axis] : kMinus[axis];
}

std::vector<int> StaticKMeansActions(const Matrix& positions, const Matrix& targets,
                                     const std::vector<int>& target_of_uav,
                                     const MoveSteps& steps) {
  std::vector<int> actions(positions.cols());
  for (Eigen::Index i = 0; i < positions.cols(); ++i) {
    actions[i] = MoveTowardTarget(positions.col(i), targets.col(target_of_uav[i]), steps);
  }
  return actions;
}

absl::StatusOr<Eigen::MatrixXd> CentroidDeployment(const env::SwarmConfig& config,
                                              const Eigen::MatrixXd& uav_positions,
                                              const Eigen::MatrixXd& users, double altitude,
                                              Rng& rng) {
  const int n = config.num_uavs;
  absl::StatusOr<Eigen::MatrixXd> targets = PlaceUavs(users, n, altitude, BoundsOf(config), rng);
  if (!targets.ok()) return targets.status();
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(uav_positions, *targets);
  if (!match.ok()) return match.status();
  const double d = config.d_min_m;
  Eigen::MatrixXd out(3, n);
  auto safe = [&](const Eigen::Vector3d& p, int upto) {
    for (int j = 0; j < upto; ++j) {
      if ((p - out.col(j)).norm() < d) return false;
    }
    return true;
  };
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d base = targets->col((*match)[i]);
    // Candidates in order: the centroid, then d_min up / down, then d_min steps along x.
    std::vector<Eigen::Vector3d> candidates = {base, base + Eigen::Vector3d(0, 0, d),
                                               base - Eigen::Vector3d(0, 0, d)};
    for (int k = 1; k <= 2 * n; ++k) {
      candidates.push_back(base + Eigen::Vector3d(k * d, 0, 0));
      candidates.push_back(base - Eigen::Vector3d(k * d, 0, 0));
    }
    bool placed = false;
    for (const Eigen::Vector3d& c : candidates) {
      if (c.z() < config.h_min_m || c.z() > config.h_max_m || c.x() < config.area.x_min ||
          c.x() > config.area.x_max || c.y() < config.area.y_min || c.y() > config.area.y_max ||
          !safe(c, i)) {
        continue;
      }
      out.col(i) = c;
      placed = true;
      break;
    }
    if (!placed) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "k-means placement: no position within d_min = %g m of UAV %d's centroid keeps C3", d,
          i + 1));
    }
  }
  return out;
}

absl::StatusOr<KmeansPlan> PlanKmeans(const env::SwarmConfig& config,
                                      const Eigen::MatrixXd& uav_positions, const Eigen::MatrixXd& users,
                                      double altitude, bool placed, Rng& rng) {
  KmeansPlan plan;
  if (placed) {
    plan.targets = uav_positions;
    plan.target_of_uav.resize(uav_positions.cols());
    std::iota(plan.target_of_uav.begin(), plan.target_of_uav.end(), 0);
    return plan;
  }
  absl::StatusOr<Eigen::MatrixXd> targets =
      PlaceUavs(users, config.num_uavs, altitude, BoundsOf(config), rng);
  if (!targets.ok()) return targets.status();
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(uav_positions, *targets);
  if (!match.ok()) return match.status();
  plan.targets = *std::move(targets);
  plan.target_of_uav = *std::move(match);
  return plan;
}

}  // namespace scfl::baselines
