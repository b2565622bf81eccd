#include "core/nn/adam.h"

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
