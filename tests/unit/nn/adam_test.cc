#include "core/nn/adam.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "tests/unit/tolerance.h"

namespace scfl::nn {
namespace {

// lr 0.1, beta1 0.9, beta2 0.999, eps 1e-8; g1 = (1, -2, 0.5), g2 = (0.5, 1, -0.25).
// Step 1: m_hat = g1, v_hat = g1^2, so dtheta = -lr * g1 / (|g1| + eps) = -0.1 sign(g1) (1 - eps/|g1|).
// Step 2, component 0: m = 0.09 + 0.05 = 0.14, m_hat = 0.14 / 0.19 = 0.736842...;
//   v = 0.000999 + 0.00025 = 0.001249, v_hat = 0.001249 / 0.001999 = 0.624812...;
//   dtheta = -0.1 * 0.736842 / (0.790451 + 1e-8) = -0.0932180.
// float32: each entry is a handful of roundings of O(0.1) values, |error| <= ~1e-8 (eps 6e-8 x 0.1 x a
// few); the step-2 values carry the moments' rounding through sqrt(v) (relative ~2 eps).
TEST(AdamTest, FirstTwoStepsMatchHandComputation) {
  using testing::Tol;
  Adam adam(3, {.lr = 0.1, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8});
  Vector g1(3), g2(3);
  g1 << 1.0, -2.0, 0.5;
  g2 << 0.5, 1.0, -0.25;
  const Vector s1 = adam.Step(g1);
  EXPECT_NEAR(s1(0), -0.1 * (1 - 1e-8), Tol(1e-15, 2e-8));
  EXPECT_NEAR(s1(1), 0.1 * (1 - 0.5e-8), Tol(1e-15, 2e-8));
  EXPECT_NEAR(s1(2), -0.1 * (1 - 2e-8), Tol(1e-15, 2e-8));
  EXPECT_EQ(adam.t(), 1);
  const Vector s2 = adam.Step(g2);
  EXPECT_NEAR(s2(0), -0.09321796270183888, Tol(1e-14, 2e-8));
  EXPECT_NEAR(s2(1), 0.02663370379756845, Tol(1e-14, 2e-8));
  EXPECT_NEAR(s2(2), -0.02663370329215361, Tol(1e-14, 2e-8));
  EXPECT_NEAR(adam.m()(0), 0.14, Tol(1e-15, 2e-8));
  EXPECT_NEAR(adam.v()(1), 0.004996, Tol(1e-15, 2e-8));
  EXPECT_EQ(adam.t(), 2);
}

TEST(AdamTest, ZeroGradientGivesZeroStep) {
  Adam adam(2, {});
  EXPECT_EQ(adam.Step(Vector::Zero(2)), Vector::Zero(2));
}

TEST(AdamTest, RestoreResumesTheSameTrajectory) {
  Adam a(2, {.lr = 0.01});
  Vector g(2);
  g << 0.3, -0.7;
  a.Step(g);
  a.Step(2 * g);
  Adam b(2, {.lr = 0.01});
  ASSERT_TRUE(b.Restore(a.m(), a.v(), a.t()).ok());
  EXPECT_EQ(a.Step(-g), b.Step(-g));
}

// StepInPlace is Step applied: the same moments and theta + Step(grad) bit for bit, step after step
// (a size that is not a multiple of any SIMD width, so the vector tails are covered too).
TEST(AdamTest, StepInPlaceEqualsThetaPlusStep) {
  constexpr int kSize = 37;
  Adam a(kSize, {.lr = 0.05}), b(kSize, {.lr = 0.05});
  Vector theta_a = Vector::LinSpaced(kSize, -1.0, 1.0), theta_b = theta_a;
  for (int step = 0; step < 5; ++step) {
    Vector g(kSize);
    for (int i = 0; i < kSize; ++i) g(i) = std::sin(1.0 + i * (step + 1));
    theta_a = theta_a + a.Step(g);
    b.StepInPlace(g, theta_b);
    ASSERT_EQ(theta_a, theta_b) << "step " << step;
    ASSERT_EQ(a.m(), b.m());
    ASSERT_EQ(a.v(), b.v());
  }
  EXPECT_EQ(b.t(), 5);
  EXPECT_NE(theta_b, Vector::LinSpaced(kSize, -1.0, 1.0));  // it moved
}

// Moments that decay below the smallest normal number are stored as 0, not as subnormals (which
// make every later step ~7x slower): restored just above FLT_MIN (DBL_MIN in double), one step with
// a zero gradient takes them just below it. The restored normal parameter is kept as it is.
TEST(AdamTest, MomentsDecayingBelowTheSmallestNormalBecomeZero) {
  constexpr Scalar kMin = std::numeric_limits<Scalar>::min();
  Adam adam(2, {.lr = 0.01});
  Vector m(2), v(2);
  m << Scalar(1.05) * kMin, Scalar(-1.05) * kMin;  // x beta1 = 0.9 -> 0.945 kMin
  v << Scalar(1.0005) * kMin, Scalar(2.0) * kMin;  // x beta2 = 0.999 -> 0.9995 kMin, 1.998 kMin
  ASSERT_TRUE(adam.Restore(m, v, 3).ok());
  Vector theta = Vector::Constant(2, 1.0);
  adam.StepInPlace(Vector::Zero(2), theta);
  EXPECT_EQ(adam.m()(0), 0);
  EXPECT_EQ(adam.m()(1), 0);
  EXPECT_EQ(adam.v()(0), 0);
  EXPECT_EQ(std::fpclassify(adam.v()(1)), FP_NORMAL);
  EXPECT_EQ(adam.v()(1), Scalar(0.999) * (Scalar(2.0) * kMin));
  EXPECT_EQ(theta, Vector::Constant(2, 1.0));  // a zero (flushed) first moment: no step
  // A subnormal gradient reads as 0 too.
  Adam fresh(1, {.lr = 0.01});
  fresh.Step(Vector::Constant(1, kMin / 4));
  EXPECT_EQ(fresh.m()(0), 0);
  EXPECT_EQ(fresh.v()(0), 0);
}

TEST(AdamTest, RestoreRejectsBadState) {
  Adam adam(2, {});
  EXPECT_EQ(adam.Restore(Vector::Zero(3), Vector::Zero(2), 1).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(adam.Restore(Vector::Zero(2), Vector::Constant(2, -1.0), 1).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(adam.Restore(Vector::Zero(2), Vector::Zero(2), -1).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(adam.t(), 0);  // nothing half-applied
}

}  // namespace
}  // namespace scfl::nn
