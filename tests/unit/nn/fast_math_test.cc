#include "core/nn/fast_math.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace scfl::nn {
namespace {

TEST(FastMathTest, TanhMatchesLibmToAFewUlp) {
  const int n = 200001;
  Matrix x(n, 1);
  for (int i = 0; i < n; ++i) x(i) = -25.0 + 50.0 * i / (n - 1);  // both branches and the seam
  Matrix y = x;
  TanhInPlace(&y);
  Scalar worst = 0;
  for (int i = 0; i < n; ++i) {
    const Scalar ref = std::tanh(x(i));
    if (ref != 0) worst = std::max(worst, std::abs(y(i) - ref) / std::abs(ref));
    else EXPECT_EQ(y(i), 0.0);
  }
  EXPECT_LT(worst, 4 * std::numeric_limits<Scalar>::epsilon());
}

TEST(FastMathTest, TanhEdgeCases) {
  using L = std::numeric_limits<Scalar>;
  Matrix x(9, 1);
  x << 0.0, 1e-300, -1e-12, L::denorm_min(), 0.625, -0.625, 400.0, L::infinity(), -L::infinity();
  Matrix y = x;
  TanhInPlace(&y);
  for (int i = 0; i < 6; ++i) {
    EXPECT_NEAR(y(i), std::tanh(x(i)), 4 * L::epsilon() * std::abs(std::tanh(x(i)))) << x(i);
  }
  EXPECT_EQ(y(6), 1.0);
  EXPECT_EQ(y(7), 1.0);
  EXPECT_EQ(y(8), -1.0);
  Matrix nan(1, 1);
  nan(0) = L::quiet_NaN();
  TanhInPlace(&nan);
  EXPECT_TRUE(std::isnan(nan(0)));
}

}  // namespace
}  // namespace scfl::nn
