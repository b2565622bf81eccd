// K-means clustering of 2-D points: k-means++ seeding (Arthur & Vassilvitskii 2007, D^2 sampling)
// followed by Lloyd iterations. The Static K-means baseline (SPEC 8) places the UAVs at the centroids of
// the user positions; see placement.h.
//
// All randomness comes from the caller's scfl::Rng, so a seed fixes the result bit for bit.
#ifndef SCFL_CORE_BASELINES_KMEANS_H_
#define SCFL_CORE_BASELINES_KMEANS_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/common/random.h"
#include <Eigen/Core>

namespace scfl::baselines {

struct KMeansOptions {
  int max_iter = 100;      // Lloyd iterations at most (one = assignment step + centroid update)
  double tol = 0.0;    // also stop once no centroid moves more than tol metres in an update
};

struct KMeansSummary {
  Eigen::MatrixXd centroids;              // 2 x k, c_j = mean of the points assigned to cluster j
  std::vector<int> assignment;       // n, a_p = index of the centroid nearest to point p (ties: lowest)
  double inertia = 0.0;          // sum_p ||x_p - c_{a_p}||^2 of the returned centroids/assignment
  int iterations = 0;                // Lloyd iterations run
  bool converged = false;            // assignments stopped changing (or the tol criterion held)
  std::vector<double> inertia_history;  // inertia after each assignment step, in order
};

// Returns k initial centroids (2 x k) chosen by k-means++: the first uniformly among the points, each
// next one with probability proportional to its squared distance to the nearest chosen centroid
// (uniformly if every point coincides with a chosen centroid).
// REQUIRES: points.rows() == 2, 1 <= k <= points.cols(), all entries finite.
Eigen::MatrixXd KMeansPlusPlusSeeds(const Eigen::MatrixXd& points, int k, Rng& rng);

// Clusters the columns of `points` (2 x n) into k clusters: k-means++ seeding, then Lloyd iterations
// until the assignment stops changing (or options.max_iter / options.tol). A cluster left empty by an
// assignment step is re-seeded at the point farthest from its current centroid (taken from a cluster
// with more than one point), which can only lower the inertia. Returns the clustering, or
// InvalidArgument if points.rows() != 2, k < 1, k > n, max_iter < 1, tol < 0 or an entry is not finite.
absl::StatusOr<KMeansSummary> KMeans(const Eigen::MatrixXd& points, int k, Rng& rng,
                                     const KMeansOptions& options = {});

}  // namespace scfl::baselines

#endif  // SCFL_CORE_BASELINES_KMEANS_H_
