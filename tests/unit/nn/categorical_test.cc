#include "core/nn/categorical.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "tests/unit/nn/gradient_check.h"

namespace scfl::nn {
namespace {

using testing::FiniteDifference;
using testing::Flatten;
using testing::RelativeError;
using testing::Unflatten;

// Finite differences of sums of log-probabilities / entropies (|f| ~ 5): in float32 the rounding
// term eps |f| / h is ~1e-4 of the gradient, so 1e-3 norm-wise; a wrong derivative is O(1) off.
constexpr double kFdTol = testing::Tol(1e-8, 1e-3);

Matrix RandomLogits(int actions, int batch, Rng& rng) {
  Matrix m(actions, batch);
  for (Eigen::Index i = 0; i < m.size(); ++i) m(i) = 2.0 * rng.Normal();
  return m;
}

TEST(CategoricalTest, LogSoftmaxColumnsSumToOneInProbabilitySpace) {
  Rng rng(1);
  Matrix logits = RandomLogits(7, 10, rng);
  logits(0, 3) = 1000.0;  // would overflow a naive exp
  logits(1, 3) = 1001.0;
  logits.col(4).setConstant(-800.0);  // would underflow a naive exp
  const Matrix log_p = LogSoftmax(logits);
  ASSERT_TRUE(log_p.allFinite());
  for (Eigen::Index b = 0; b < logits.cols(); ++b) {
    EXPECT_NEAR(log_p.col(b).array().exp().sum(), 1.0, testing::Tol(1e-14, 5e-7)) << "column " << b;  // 7 terms, each rounded
  }
  EXPECT_NEAR(log_p(1, 3), -std::log1p(std::exp(-1.0)), testing::Tol(1e-14, 1e-7));
  EXPECT_NEAR(log_p(0, 4), -std::log(7.0), testing::Tol(1e-14, 2e-7));
}

TEST(CategoricalTest, EntropyOfUniformIsLogN) {
  const Matrix logits = Matrix::Constant(7, 2, 0.3);
  const Vector h = Entropy(logits);
  EXPECT_NEAR(h(0), std::log(7.0), testing::Tol(1e-14, 2e-7));
  EXPECT_NEAR(h(1), std::log(7.0), testing::Tol(1e-14, 2e-7));
}

TEST(CategoricalTest, EntropyIgnoresImpossibleActions) {
  Matrix logits(3, 1);
  logits << 0.0, 0.0, -std::numeric_limits<Scalar>::infinity();
  EXPECT_NEAR(Entropy(logits)(0), std::log(2.0), testing::Tol(1e-14, 1e-7));
  const Matrix d = DEntropyDLogits(logits);
  EXPECT_TRUE(d.allFinite());
}

TEST(CategoricalTest, LogProbGradientMatchesFiniteDifferences) {
  Rng rng(2);
  const int n = 7, batch = 6;
  const Matrix logits = RandomLogits(n, batch, rng);
  const std::vector<int> actions = {0, 6, 3, 3, 1, 5};
  const Vector r = RandomLogits(batch, 1, rng);  // L = sum_b r_b log pi(a_b)
  const Matrix analytic = DLogProbDLogits(logits, actions) * r.asDiagonal();
  auto f = [&](const Vector& z) { return r.dot(LogProb(Unflatten(z, n, batch), actions)); };
  EXPECT_LT(RelativeError(Flatten(analytic), FiniteDifference(f, Flatten(logits))), kFdTol);
  // Value: log pi(a) = z_a - logsumexp(z).
  const Scalar lse = std::log(logits.col(1).array().exp().sum());
  EXPECT_NEAR(LogProb(logits, actions)(1), logits(6, 1) - lse, testing::Tol(1e-13, 5e-7));
}

TEST(CategoricalTest, EntropyGradientMatchesFiniteDifferences) {
  Rng rng(3);
  const int n = 7, batch = 6;
  const Matrix logits = RandomLogits(n, batch, rng);
  const Vector r = RandomLogits(batch, 1, rng);
  const Matrix analytic = DEntropyDLogits(logits) * r.asDiagonal();
  auto f = [&](const Vector& z) { return r.dot(Entropy(Unflatten(z, n, batch))); };
  EXPECT_LT(RelativeError(Flatten(analytic), FiniteDifference(f, Flatten(logits))), kFdTol);
}

// Seeded chi-square goodness of fit of Sample against softmax: 7 actions (6 degrees of freedom),
// 70000 draws; the 0.999 quantile of chi^2_6 is 22.46.
TEST(CategoricalTest, SampleFrequenciesMatchSoftmax) {
  Vector logits(7);
  logits << 0.5, -1.0, 2.0, 0.0, 1.2, -0.3, 0.8;
  const Vector p = LogSoftmax(logits).array().exp().matrix();
  Rng rng = Rng::Stream(42, "categorical-test");
  const int draws = 70000;
  Vector counts = Vector::Zero(7);
  for (int i = 0; i < draws; ++i) counts(Sample(logits, rng)) += 1;
  Scalar chi2 = 0;
  for (int a = 0; a < 7; ++a) {
    const Scalar expected = draws * p(a);
    chi2 += (counts(a) - expected) * (counts(a) - expected) / expected;
  }
  EXPECT_LT(chi2, 22.46);
}

TEST(CategoricalTest, SampleNeverPicksImpossibleActions) {
  Vector logits(3);
  logits << -std::numeric_limits<Scalar>::infinity(), 0.0, -std::numeric_limits<Scalar>::infinity();
  Rng rng(9);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(Sample(logits, rng), 1);
}

TEST(CategoricalTest, GreedyIsArgmaxWithLowestIndexOnTies) {
  Vector logits(5);
  logits << 0.1, 3.0, -2.0, 3.0, 1.0;
  EXPECT_EQ(Greedy(logits), 1);
  logits(4) = 3.5;
  EXPECT_EQ(Greedy(logits), 4);
}

}  // namespace
}  // namespace scfl::nn
