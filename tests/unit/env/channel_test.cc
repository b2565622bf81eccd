#include "core/env/channel.h"

#include <cmath>

#include <gtest/gtest.h>

namespace scfl::env {
namespace {

TEST(Channel, FreeSpaceLossAtOneMetreIs38_4684dB) {
  EXPECT_NEAR(FsplDb(1.0, 2e9), 38.4684, 5e-5);
  // 20 dB per decade.
  EXPECT_NEAR(FsplDb(1000.0, 2e9) - FsplDb(100.0, 2e9), 20.0, 1e-12);
}

TEST(Channel, NamedEnvironmentsCarrySpecConstants) {
  auto u = LosEnvironmentByName("urban");
  ASSERT_TRUE(u.ok());
  EXPECT_DOUBLE_EQ(u->a, 9.61);
  EXPECT_DOUBLE_EQ(u->b, 0.16);
  EXPECT_DOUBLE_EQ(u->eta_los_db, 1.0);
  EXPECT_DOUBLE_EQ(u->eta_nlos_db, 20.0);
  auto h = LosEnvironmentByName("highrise");
  ASSERT_TRUE(h.ok());
  EXPECT_DOUBLE_EQ(h->a, 27.23);
  EXPECT_DOUBLE_EQ(h->eta_nlos_db, 34.0);
  EXPECT_TRUE(LosEnvironmentByName("suburban").ok());
  EXPECT_TRUE(LosEnvironmentByName("dense_urban").ok());
  auto bad = LosEnvironmentByName("jungle");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("jungle"), std::string::npos);
}

TEST(Channel, LosProbabilityLimitsAndMonotonicity) {
  for (const char* name : {"suburban", "urban", "dense_urban", "highrise"}) {
    const LosEnvironment e = *LosEnvironmentByName(name);
    // psi -> 90 deg: close to 1 / (1 + a exp(-b (90 - a))); psi = a: exactly 1 / (1 + a).
    EXPECT_NEAR(LosProbability(e.a, e), 1.0 / (1.0 + e.a), 1e-15) << name;
    EXPECT_NEAR(LosProbability(90.0, e), 1.0 / (1.0 + e.a * std::exp(-e.b * (90.0 - e.a))), 1e-15);
    // Low elevation: far below 0.5; strictly increasing in elevation.
    EXPECT_LT(LosProbability(0.0, e), 0.2) << name;
    double prev = -1.0;
    for (double psi = 0.0; psi <= 90.0; psi += 0.5) {
      const double p = LosProbability(psi, e);
      EXPECT_GE(p, prev) << name << " at " << psi;  // non-decreasing (saturates at 1 in double)
      if (p < 1.0 - 1e-12) EXPECT_GT(p, prev) << name << " at " << psi;
      EXPECT_GE(p, 0.0);
      EXPECT_LE(p, 1.0);
      prev = p;
    }
  }
  // Suburban directly overhead is almost surely LoS.
  EXPECT_GT(LosProbability(90.0, *LosEnvironmentByName("suburban")), 0.999);
}

TEST(Channel, UavPathLossIsTheDbAverageOfEq3) {
  const LosEnvironment e = *LosEnvironmentByName("urban");
  const double r = 300.0, h = 100.0;
  const double d = std::sqrt(r * r + h * h);
  const double psi = std::atan(h / r) * 180.0 / kPi;
  const double p = 1.0 / (1.0 + 9.61 * std::exp(-0.16 * (psi - 9.61)));
  const double expected = p * (FsplDb(d, 2e9) + 1.0) + (1.0 - p) * (FsplDb(d, 2e9) + 20.0);
  EXPECT_NEAR(UavPathLossDb(r, h, e, 2e9), expected, 1e-12);
  // Directly overhead: elevation 90 degrees.
  EXPECT_NEAR(UavPathLossDb(0.0, h, e, 2e9),
              FsplDb(h, 2e9) + 20.0 - LosProbability(90.0, e) * 19.0, 1e-12);
}

TEST(Channel, GbsPathLossLogDistanceWithShadowing) {
  ChannelParams p;
  EXPECT_NEAR(GbsPathLossDb(1.0, 0.0, p), 38.4684, 5e-5);
  EXPECT_NEAR(GbsPathLossDb(100.0, 0.0, p), FsplDb(1.0, 2e9) + 70.0, 1e-12);  // 10 * 3.5 * 2
  EXPECT_NEAR(GbsPathLossDb(100.0, 6.5, p) - GbsPathLossDb(100.0, 0.0, p), 6.5, 1e-12);
  EXPECT_NEAR(GbsPathLossDb(0.2, 0.0, p), GbsPathLossDb(1.0, 0.0, p), 1e-12);  // max(d, d_ref)
}

TEST(Channel, NoisePowerOf20MHz) {
  ChannelParams p;
  EXPECT_NEAR(NoiseDbm(p), -174.0 + 73.0103, 1e-4);
  p.noise_figure_db = 7.0;
  EXPECT_NEAR(NoiseDbm(p), -93.98970004336019, 1e-9);
}

}  // namespace
}  // namespace scfl::env
