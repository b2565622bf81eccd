#include "core/nn/value_loss.h"

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "tests/unit/nn/gradient_check.h"

namespace scfl::nn {
namespace {

TEST(ValueLossTest, AnalyticalValue) {
  Matrix v(2, 2), t(2, 2);
  v << 1.0, 2.0, 3.0, 4.0;
  t << 0.0, 2.0, 1.0, 1.0;
  // errors: (1, 0; 2, 3) -> sum of squares 1 + 0 + 4 + 9 = 14, 0.5 * 14 / 2 = 3.5
  Matrix dv;
  EXPECT_DOUBLE_EQ(ValueLoss(v, t, &dv), 3.5);
  Matrix expected(2, 2);
  expected << 0.5, 0.0, 1.0, 1.5;
  EXPECT_LT((dv - expected).norm(), testing::Tol(1e-15, 1e-7));
}

TEST(ValueLossTest, GradientMatchesFiniteDifferences) {
  Rng rng(3);
  const int k = 5, batch = 7;
  Matrix v(k, batch), t(k, batch);
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    v(i) = rng.Normal();
    t(i) = rng.Normal();
  }
  Matrix dv;
  ValueLoss(v, t, &dv);
  auto f = [&](const Vector& x) { return ValueLoss(testing::Unflatten(x, k, batch), t, nullptr); };
  const Vector fd = testing::FiniteDifference(f, testing::Flatten(v));
  // The loss is quadratic (no truncation error); in float32 the rounding of the loss, ~eps x 35
  // terms of O(1), over 2h = 6e-3 gives ~3e-4 of the gradient, so 2e-3.
  EXPECT_LT(testing::RelativeError(testing::Flatten(dv), fd), testing::Tol(1e-8, 2e-3));
}

}  // namespace
}  // namespace scfl::nn
