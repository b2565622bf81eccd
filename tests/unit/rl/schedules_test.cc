#include "core/rl/schedules.h"

#include <cmath>

#include <gtest/gtest.h>

namespace scfl::rl {
namespace {

TEST(SchedulesTest, ClipEpsilonAnnealsLinearlyToZero) {
  EXPECT_DOUBLE_EQ(ClipEpsilon(0.0), 0.2);
  EXPECT_DOUBLE_EQ(ClipEpsilon(0.25), 0.15);
  EXPECT_DOUBLE_EQ(ClipEpsilon(1.0), 0.0);
  EXPECT_DOUBLE_EQ(ClipEpsilon(1.5), 0.0);   // clamped
  EXPECT_DOUBLE_EQ(ClipEpsilon(-1.0), 0.2);  // clamped
}

TEST(SchedulesTest, EntropyCoefficientDecaysPerEpisode) {
  EXPECT_DOUBLE_EQ(EntropyCoefficient(0), 0.05);
  EXPECT_DOUBLE_EQ(EntropyCoefficient(1), 0.05 * 0.99);
  EXPECT_NEAR(EntropyCoefficient(300), 0.05 * std::exp(300 * std::log(0.99)), 1e-15);
}

}  // namespace
}  // namespace scfl::rl
