#include "core/rl/schedules.h"

#include <cmath>

#include <gtest/gtest.h>

#include "tests/unit/tolerance.h"

namespace scfl::rl {
namespace {

// The schedules return nn::Scalar: equal to 4 ulps of it (EXPECT_DOUBLE_EQ in the double build,
// EXPECT_FLOAT_EQ with float32 networks, where 0.2 itself is only 0.2 to 1.5e-8).
#define EXPECT_SCALAR_EQ(a, b)                                   \
  do {                                                           \
    if constexpr (scfl::testing::kFloat32) EXPECT_FLOAT_EQ(a, b); \
    else EXPECT_DOUBLE_EQ(a, b);                                 \
  } while (false)

TEST(SchedulesTest, ClipEpsilonAnnealsLinearlyToZero) {
  EXPECT_SCALAR_EQ(ClipEpsilon(0.0), 0.2);
  EXPECT_SCALAR_EQ(ClipEpsilon(0.25), 0.15);
  EXPECT_SCALAR_EQ(ClipEpsilon(1.0), 0.0);
  EXPECT_SCALAR_EQ(ClipEpsilon(1.5), 0.0);   // clamped
  EXPECT_SCALAR_EQ(ClipEpsilon(-1.0), 0.2);  // clamped
}

TEST(SchedulesTest, EntropyCoefficientDecaysPerEpisode) {
  EXPECT_SCALAR_EQ(EntropyCoefficient(0), 0.05);
  EXPECT_SCALAR_EQ(EntropyCoefficient(1), 0.05 * 0.99);
  // The reference in double from the constants as the schedule holds them (in float32 0.99 is
  // 0.99 + 9.5e-9, which 300 powers make a 2.9e-6 relative difference from 0.99^300 that is the
  // constant's, not the schedule's). float32: 8 eps (eps = 6e-8) relative: pow and the product
  // each round once; one episode more or less is off by 1%.
  const double initial = kInitialEntropyCoef, decay = kEntropyDecayPerEpisode;
  const double expected = initial * std::exp(300 * std::log(decay));
  EXPECT_NEAR(EntropyCoefficient(300), expected, scfl::testing::Tol(1e-15, 8 * 6e-8 * expected));
}

}  // namespace
}  // namespace scfl::rl
