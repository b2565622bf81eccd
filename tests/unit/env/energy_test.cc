#include "core/env/energy.h"

#include <gtest/gtest.h>

namespace scfl::env {
namespace {

TEST(Propulsion, SpecReferenceValues) {
  EXPECT_NEAR(PropulsionPowerW(0.0), 168.484, 5e-4);
  EXPECT_NEAR(PropulsionPowerW(10.0), 126.029, 5e-4);
  EXPECT_NEAR(PropulsionPowerW(20.0), 178.296, 5e-4);
}

TEST(Propulsion, HoverIsBladePlusInducedPower) {
  PropulsionParams p;
  p.p0_w = 50.0;
  p.pi_w = 30.0;
  EXPECT_DOUBLE_EQ(PropulsionPowerW(0.0, p), 80.0);
}

TEST(Propulsion, UShapedWithMinimumBetweenTenAndTwentyMetresPerSecond) {
  double best_v = 0.0, best = 1e9;
  for (double v = 0.0; v <= 30.0; v += 0.1) {
    const double p = PropulsionPowerW(v);
    if (p < best) {
      best = p;
      best_v = v;
    }
  }
  EXPECT_GT(best_v, 8.0);
  EXPECT_LT(best_v, 15.0);
  EXPECT_LT(best, PropulsionPowerW(0.0));
  EXPECT_LT(best, PropulsionPowerW(25.0));
}

}  // namespace
}  // namespace scfl::env
