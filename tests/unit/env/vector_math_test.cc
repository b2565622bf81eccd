#include "core/env/vector_math.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace scfl::env {
namespace {

TEST(VectorMath, AtanNonNegativeMatchesStdAtan) {
  Eigen::ArrayXd x(10);
  x << 0.0, 1e-12, 0.1, 0.4142, 0.66, 1.0, 2.4142, 10.0, 1e10, std::numeric_limits<double>::infinity();
  const Eigen::ArrayXd y = AtanNonNegative(x);
  for (int i = 0; i < x.size(); ++i) EXPECT_NEAR(y[i], std::atan(x[i]), 4e-16 * std::atan(x[i])) << x[i];
}

TEST(VectorMath, Log1pNonNegativeMatchesStdLog1p) {
  Eigen::ArrayXd x(1000);
  for (int i = 0; i < x.size(); ++i) x[i] = std::pow(10.0, -20.0 + 30.0 * i / (x.size() - 1));  // 1e-20..1e10
  x[0] = 0.0;
  Eigen::ArrayXd u, y;
  Log1pNonNegative(x, &u, &y);
  for (int i = 0; i < x.size(); ++i) {
    const double want = std::log1p(x[i]);
    ASSERT_NEAR(y[i], want, 1e-15 * want) << x[i];
  }
  EXPECT_EQ(y[0], 0.0);
  EXPECT_EQ(y[1], x[1]);  // u == 1: x itself
}

}  // namespace
}  // namespace scfl::env
