#include "core/baselines/kmeans.h"

#include <algorithm>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace scfl::baselines {
namespace {

using Matrix = Eigen::MatrixXd;
using Scalar = double;

// Squared distance from point column p to centroid column j.
Scalar SquaredDistance(const Matrix& points, Eigen::Index p, const Matrix& centroids,
                       Eigen::Index j) {
  return (points.col(p) - centroids.col(j)).squaredNorm();
}

// Assigns every point to its nearest centroid (ties: the lowest index); writes the assignment and the
// squared distance to the assigned centroid, returns the inertia sum_p d_p^2.
Scalar Assign(const Matrix& points, const Matrix& centroids, std::vector<int>* assignment,
              std::vector<Scalar>* d2) {
  Scalar inertia = 0.0;
  for (Eigen::Index p = 0; p < points.cols(); ++p) {
    int best = 0;
    Scalar best_d2 = SquaredDistance(points, p, centroids, 0);
    for (Eigen::Index j = 1; j < centroids.cols(); ++j) {
      const Scalar d = SquaredDistance(points, p, centroids, j);
      if (d < best_d2) {
        best_d2 = d;
        best = static_cast<int>(j);
      }
    }
    (*assignment)[p] = best;
    (*d2)[p] = best_d2;
    inertia += best_d2;
  }
  return inertia;
}

// Re-seeds each empty cluster at the point farthest from its centroid among clusters that keep at
// least one other point. Moving that point into the empty cluster sets its term of the inertia to 0
// and leaves every other term alone, so the inertia cannot grow. Returns the repaired inertia.
Scalar RepairEmptyClusters(const Matrix& points, Matrix* centroids, std::vector<int>* assignment,
                           std::vector<Scalar>* d2, Scalar inertia) {
  const int k = static_cast<int>(centroids->cols());
  std::vector<int> count(k, 0);
  for (int a : *assignment) ++count[a];
  for (int j = 0; j < k; ++j) {
    if (count[j] > 0) continue;
    Eigen::Index far = -1;
    for (Eigen::Index p = 0; p < points.cols(); ++p) {
      if (count[(*assignment)[p]] < 2) continue;
      if (far < 0 || (*d2)[p] > (*d2)[far]) far = p;
    }
    // n >= k guarantees a cluster with two or more points while another is empty.
    --count[(*assignment)[far]];
    ++count[j];
    (*assignment)[far] = j;
    inertia -= (*d2)[far];
    (*d2)[far] = 0.0;
    centroids->col(j) = points.col(far);
  }
  return inertia;
}

}  // namespace

Matrix KMeansPlusPlusSeeds(const Matrix& points, int k, Rng& rng) {
  const Eigen::Index n = points.cols();
  Matrix centroids(2, k);
  centroids.col(0) = points.col(static_cast<Eigen::Index>(rng.UniformInt(n)));
  // d2[p] = squared distance of point p to its nearest chosen centroid.
  std::vector<Scalar> d2(n);
  for (Eigen::Index p = 0; p < n; ++p) d2[p] = SquaredDistance(points, p, centroids, 0);
  for (int j = 1; j < k; ++j) {
    Scalar total = 0.0;
    for (Scalar d : d2) total += d;
    Eigen::Index pick = n - 1;
    if (total > 0.0) {
      const Scalar u = rng.Uniform() * total;  // D^2 sampling
      Scalar cumulative = 0.0;
      for (Eigen::Index p = 0; p < n; ++p) {
        cumulative += d2[p];
        if (u < cumulative) {
          pick = p;
          break;
        }
      }
      // Rounding can leave u >= the final cumulative sum; take the last point with d2 > 0 then.
      while (d2[pick] <= 0.0) --pick;
    } else {
      pick = static_cast<Eigen::Index>(rng.UniformInt(n));
    }
    centroids.col(j) = points.col(pick);
    for (Eigen::Index p = 0; p < n; ++p) {
      d2[p] = std::min(d2[p], SquaredDistance(points, p, centroids, j));
    }
  }
  return centroids;
}

absl::StatusOr<KMeansSummary> KMeans(const Matrix& points, int k, Rng& rng,
                                     const KMeansOptions& options) {
  if (points.rows() != 2) {
    return absl::InvalidArgumentError(
        absl::StrFormat("KMeans: points must be 2 x n, got %d rows", points.rows()));
  }
  if (k < 1 || k > points.cols()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("KMeans: k = %d must be in [1, n = %d]", k, points.cols()));
  }
  if (options.max_iter < 1 || !(options.tol >= 0.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "KMeans: need max_iter >= 1 and tol >= 0, got %d and %g", options.max_iter, options.tol));
  }
  if (!points.allFinite()) {
    return absl::InvalidArgumentError("KMeans: points contain NaN or Inf");
  }

  const Eigen::Index n = points.cols();
  KMeansSummary summary;
  summary.centroids = KMeansPlusPlusSeeds(points, k, rng);
  summary.assignment.assign(n, -1);
  std::vector<int> previous(n, -1);
  std::vector<Scalar> d2(n);
  std::vector<int> count(k);
  Matrix sums(2, k);
  bool settled = false;  // the last update moved no centroid more than options.tol
  while (true) {
    // Assignment step (plus empty-cluster repair): the inertia of (centroids, assignment).
    Scalar inertia = Assign(points, summary.centroids, &summary.assignment, &d2);
    inertia = RepairEmptyClusters(points, &summary.centroids, &summary.assignment, &d2, inertia);
    summary.inertia = inertia;
    summary.inertia_history.push_back(inertia);
    if (summary.assignment == previous || settled) {
      summary.converged = true;
      break;
    }
    if (summary.iterations == options.max_iter) break;
    previous = summary.assignment;

    // Update step: each centroid moves to the mean of its points.
    sums.setZero();
    std::fill(count.begin(), count.end(), 0);
    for (Eigen::Index p = 0; p < n; ++p) {
      sums.col(summary.assignment[p]) += points.col(p);
      ++count[summary.assignment[p]];
    }
    Scalar max_shift = 0.0;
    for (int j = 0; j < k; ++j) {
      const Eigen::VectorXd mean = sums.col(j) / static_cast<Scalar>(count[j]);
      max_shift = std::max(max_shift, (mean - summary.centroids.col(j)).norm());
      summary.centroids.col(j) = mean;
    }
    ++summary.iterations;
    settled = options.tol > 0.0 && max_shift <= options.tol;
  }
  return summary;
}

}  // namespace scfl::baselines
