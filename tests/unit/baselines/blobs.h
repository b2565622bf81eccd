// Seeded test data shared by the baselines tests.
#ifndef SCFL_TESTS_UNIT_BASELINES_BLOBS_H_
#define SCFL_TESTS_UNIT_BASELINES_BLOBS_H_

#include "core/common/random.h"
#include "core/nn/types.h"

namespace scfl::baselines::testing {

// `per_blob` points around each column of `centres` (2 x C), isotropic Gaussian with `sigma`.
// Points are stored blob by blob.
inline Eigen::MatrixXd GaussianBlobs(const Eigen::MatrixXd& centres, int per_blob, double sigma, Rng& rng) {
  Eigen::MatrixXd points(2, centres.cols() * per_blob);
  for (Eigen::Index c = 0; c < centres.cols(); ++c) {
    for (int p = 0; p < per_blob; ++p) {
      points(0, c * per_blob + p) = rng.Normal(centres(0, c), sigma);
      points(1, c * per_blob + p) = rng.Normal(centres(1, c), sigma);
    }
  }
  return points;
}

}  // namespace scfl::baselines::testing

#endif  // SCFL_TESTS_UNIT_BASELINES_BLOBS_H_
