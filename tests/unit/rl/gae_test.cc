#include "core/rl/gae.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "tests/unit/tolerance.h"

namespace scfl::rl {
namespace {

using nn::Matrix;
using nn::Scalar;

Matrix RandomMatrix(Eigen::Index rows, Eigen::Index cols, Rng& rng) {
  Matrix m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m(i) = rng.Normal();
  return m;
}

TEST(GaeTest, LambdaOneGivesDiscountedReturnMinusValue) {
  Rng rng(1);
  const int t_count = 7, k_count = 5;
  const Scalar gamma = 0.9;
  const Matrix r = RandomMatrix(t_count, k_count, rng);
  const Matrix v = RandomMatrix(t_count + 1, k_count, rng);
  absl::StatusOr<GaeResult> gae =
      VectorGae(r, v, std::vector<bool>(t_count, false), {.gamma = gamma, .lambda = 1.0});
  ASSERT_TRUE(gae.ok()) << gae.status();
  // The reference is summed in double from the network-precision inputs, so only VectorGae's own
  // rounding counts. float32: 1e-5. Each of the T = 7 backward steps rounds delta and A
  // (|r|, |V| < 3.6, |A| < 5.5 here) by ~4 eps 6 = 1.4e-6 (eps = 6e-8), and an earlier step's
  // error is carried on times gamma, so at most 1.4e-6 (1 + 0.9 + ... + 0.9^6) = 7.3e-6. A wrong
  // discount power or a lost bootstrap is off by > 0.1.
  const double tol = scfl::testing::Tol(1e-12, 1e-5);
  for (int k = 0; k < k_count; ++k) {
    for (int t = 0; t < t_count; ++t) {
      // G_t = sum_{j >= t} gamma^(j - t) r_j + gamma^(T - t) V_T
      double g = std::pow(double{gamma}, t_count - t) * v(t_count, k);
      for (int j = t; j < t_count; ++j) g += std::pow(double{gamma}, j - t) * r(j, k);
      EXPECT_NEAR(gae->advantages(t, k), g - v(t, k), tol) << "t " << t << " k " << k;
      EXPECT_NEAR(gae->returns(t, k), g, tol);
    }
  }
}

TEST(GaeTest, LambdaZeroGivesTdResidual) {
  Rng rng(2);
  const int t_count = 6, k_count = 3;
  const Matrix r = RandomMatrix(t_count, k_count, rng);
  const Matrix v = RandomMatrix(t_count + 1, k_count, rng);
  absl::StatusOr<GaeResult> gae =
      VectorGae(r, v, std::vector<bool>(t_count, false), {.gamma = 0.99, .lambda = 0.0});
  ASSERT_TRUE(gae.ok());
  const Matrix expected = r + 0.99 * v.bottomRows(t_count) - v.topRows(t_count);
  EXPECT_LT((gae->advantages - expected).norm(), 1e-13);
}

TEST(GaeTest, DoneCutsBootstrapAndTrace) {
  Rng rng(3);
  const int t_count = 8, k_count = 5;
  Matrix r = RandomMatrix(t_count, k_count, rng);
  Matrix v = RandomMatrix(t_count + 1, k_count, rng);
  std::vector<bool> dones(t_count, false);
  dones[3] = true;  // the episode ends at step 3; step 4 starts a new one
  absl::StatusOr<GaeResult> full = VectorGae(r, v, dones);
  ASSERT_TRUE(full.ok());
  // At the terminal step: A_3 = r_3 - V_3 (no bootstrap, no trace from step 4).
  for (int k = 0; k < k_count; ++k) EXPECT_NEAR(full->advantages(3, k), r(3, k) - v(3, k), 1e-14);
  // Steps 0..3 do not depend on anything after step 3.
  Matrix r2 = r, v2 = v;
  r2.bottomRows(4) = RandomMatrix(4, k_count, rng);
  v2.bottomRows(5) = RandomMatrix(5, k_count, rng);
  absl::StatusOr<GaeResult> perturbed = VectorGae(r2, v2, dones);
  ASSERT_TRUE(perturbed.ok());
  EXPECT_LT((full->advantages.topRows(4) - perturbed->advantages.topRows(4)).norm(), 1e-15);
  // Steps 4..7 equal the GAE of that episode alone.
  absl::StatusOr<GaeResult> tail =
      VectorGae(r.bottomRows(4), v.bottomRows(5), std::vector<bool>(4, false));
  ASSERT_TRUE(tail.ok());
  EXPECT_LT((full->advantages.bottomRows(4) - tail->advantages).norm(), 1e-14);
}

TEST(GaeTest, ObjectivesAreIndependentColumns) {
  Rng rng(4);
  const Matrix r = RandomMatrix(5, 4, rng);
  const Matrix v = RandomMatrix(6, 4, rng);
  const std::vector<bool> dones = {false, true, false, false, false};
  absl::StatusOr<GaeResult> all = VectorGae(r, v, dones);
  ASSERT_TRUE(all.ok());
  for (int k = 0; k < 4; ++k) {
    absl::StatusOr<GaeResult> one = VectorGae(r.col(k), v.col(k), dones);
    ASSERT_TRUE(one.ok());
    EXPECT_LT((all->advantages.col(k) - one->advantages.col(0)).norm(), 1e-15);
  }
}

TEST(GaeTest, RejectsBadShapesAndValues) {
  const Matrix r = Matrix::Zero(4, 5);
  EXPECT_FALSE(VectorGae(r, Matrix::Zero(4, 5), std::vector<bool>(4)).ok());  // no bootstrap row
  EXPECT_FALSE(VectorGae(r, Matrix::Zero(5, 4), std::vector<bool>(4)).ok());
  EXPECT_FALSE(VectorGae(r, Matrix::Zero(5, 5), std::vector<bool>(3)).ok());
  EXPECT_FALSE(VectorGae(r, Matrix::Zero(5, 5), std::vector<bool>(4), {.gamma = 1.5}).ok());
  Matrix bad = r;
  bad(1, 1) = INFINITY;
  EXPECT_FALSE(VectorGae(bad, Matrix::Zero(5, 5), std::vector<bool>(4)).ok());
  EXPECT_TRUE(VectorGae(r, Matrix::Zero(5, 5), std::vector<bool>(4)).ok());
}

}  // namespace
}  // namespace scfl::rl
