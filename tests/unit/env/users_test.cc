// Statistical and invariant tests of the user distributions (eqs. 6-8) and RPGM + Gauss-Markov
// mobility (eq. 9). Every statistical check uses a fixed seed and a tolerance of several standard
// errors, and each is paired with a case (or a model property) that the same check would reject.
#include "core/env/users.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace scfl::env {
namespace {

UserProcessOptions Options(UserLayout layout, int num_users) {
  UserProcessOptions o;
  o.layout = layout;
  o.num_users = num_users;
  return o;
}

UserPopulation Make(const UserProcessOptions& o, const Area& area, uint64_t seed) {
  EXPECT_TRUE(Validate(o).ok());
  EXPECT_TRUE(Validate(area).ok());
  Rng rng(seed);
  UserPopulation pop;
  pop.Reset(o, area, rng);
  return pop;
}

// Pearson chi-square of the counts of `p` over a bins x bins grid on `area` against uniform.
double UniformChiSquare(const Eigen::Matrix2Xd& p, const Area& area, int bins) {
  std::vector<double> counts(bins * bins, 0.0);
  for (Eigen::Index u = 0; u < p.cols(); ++u) {
    const int i = std::min(
        bins - 1, static_cast<int>((p(0, u) - area.x_min) / (area.x_max - area.x_min) * bins));
    const int j = std::min(
        bins - 1, static_cast<int>((p(1, u) - area.y_min) / (area.y_max - area.y_min) * bins));
    counts[i * bins + j] += 1.0;
  }
  const double expected = static_cast<double>(p.cols()) / (bins * bins);
  double chi2 = 0.0;
  for (double c : counts) chi2 += (c - expected) * (c - expected) / expected;
  return chi2;
}

// Mean distance from each point to its nearest other point (brute force).
double MeanNearestNeighbour(const Eigen::Matrix2Xd& p) {
  double sum = 0.0;
  for (Eigen::Index i = 0; i < p.cols(); ++i) {
    double best = std::numeric_limits<double>::infinity();
    for (Eigen::Index j = 0; j < p.cols(); ++j) {
      if (j != i) best = std::min(best, (p.col(i) - p.col(j)).squaredNorm());
    }
    sum += std::sqrt(best);
  }
  return sum / static_cast<double>(p.cols());
}

// Expected mean nearest-neighbour distance, in units of sigma, among n i.i.d. points of N(0, I_2):
//   E[D] = int_0^inf rho e^{-rho^2/2} int_0^inf (1 - F(rho, r))^{n-1} dr drho,
// with F(rho, r) = int_0^r t e^{-(t^2 + rho^2)/2} I_0(rho t) dt the Gaussian mass of the disc of
// radius r around a point at distance rho from the centre (trapezoid rule; converged to 1e-4
// relative).
double GaussianMeanNearestNeighbour(int n) {
  constexpr double kDrho = 0.05, kDr = 0.004;
  double total = 0.0;
  for (double rho = kDrho / 2; rho < 6.0; rho += kDrho) {
    double mass = 0.0, prev_density = 0.0, expected = 0.0;
    for (double r = 0.0;; r += kDr) {
      const double survival = std::pow(1.0 - mass, n - 1);
      if (survival < 1e-12) break;
      const double t = r + kDr;
      const double density = t * std::exp(-(t - rho) * (t - rho) / 2) *
                             std::cyl_bessel_i(0.0, rho * t) * std::exp(-rho * t);
      const double next_mass = std::min(1.0, mass + 0.5 * (prev_density + density) * kDr);
      expected += 0.5 * (survival + std::pow(1.0 - next_mass, n - 1)) * kDr;
      mass = next_mass;
      prev_density = density;
    }
    total += rho * std::exp(-rho * rho / 2) * kDrho * expected;
  }
  return total;
}

bool Inside(const Eigen::Matrix2Xd& p, const Area& a) {
  for (Eigen::Index u = 0; u < p.cols(); ++u) {
    if (!(p(0, u) >= a.x_min && p(0, u) <= a.x_max && p(1, u) >= a.y_min && p(1, u) <= a.y_max)) {
      return false;
    }
  }
  return true;
}

// Folds an unfolded coordinate s into [lo, hi] (an ideal billiard) for the reflection check.
double Fold(double s, double lo, double hi) {
  const double w = hi - lo;
  double d = std::fmod(s - lo, 2 * w);
  if (d < 0) d += 2 * w;
  return d > w ? lo + 2 * w - d : lo + d;
}

// The 99.9% quantile of chi-square with 99 degrees of freedom (10 x 10 grid).
constexpr double kChi2Df99Q999 = 148.23;

TEST(UserPopulationTest, RuralIsUniformAndAClusteredSampleIsNot) {
  const Area area;
  const UserPopulation rural = Make(Options(UserLayout::kRural, 20000), area, 11);
  EXPECT_LT(UniformChiSquare(rural.positions(), area, 10), kChi2Df99Q999);
  EXPECT_TRUE(
      std::all_of(rural.cluster().begin(), rural.cluster().end(), [](int c) { return c == -1; }));
  EXPECT_EQ(rural.reference_points().cols(), 0);

  // Power: the same check rejects the urban and the suburban layouts by far.
  const UserPopulation urban = Make(Options(UserLayout::kUrban, 20000), area, 11);
  EXPECT_GT(UniformChiSquare(urban.positions(), area, 10), 10 * kChi2Df99Q999);
  const UserPopulation suburban = Make(Options(UserLayout::kSuburban, 20000), area, 11);
  EXPECT_GT(UniformChiSquare(suburban.positions(), area, 10), 10 * kChi2Df99Q999);
}

TEST(UserPopulationTest, RuralNearestNeighbourMatchesPoisson) {
  // Donnelly's edge-corrected mean NN distance of n uniform points in a region of area A, perimeter
  // P: 0.5 sqrt(A / n) + (0.0514 + 0.041 / sqrt(n)) P / n.
  const Area area;
  constexpr int kM = 2000;
  double mean_nn = 0.0;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    mean_nn +=
        MeanNearestNeighbour(Make(Options(UserLayout::kRural, kM), area, seed).positions()) / 4;
  }
  const double donnelly =
      0.5 * std::sqrt(4e6 / kM) + (0.0514 + 0.041 / std::sqrt(kM)) * 8000.0 / kM;
  EXPECT_NEAR(mean_nn / donnelly, 1.0, 0.02);
}

TEST(UserPopulationTest, UrbanNearestNeighbourFarBelowRural) {
  // SPEC values (C = 4 hotspots, sigma_pop = 100 m, 2 km square): the Thomas process packs the same
  // M users into hotspots, so the mean NN distance is ~0.44x the rural one (~0.5x predicted by the
  // local density sqrt(2 pi C) sigma_pop / sqrt(M) against 0.5 L / sqrt(M)).
  const Area area;
  constexpr int kM = 2000;
  double ratio = 0.0;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const double urban =
        MeanNearestNeighbour(Make(Options(UserLayout::kUrban, kM), area, seed).positions());
    const double rural =
        MeanNearestNeighbour(Make(Options(UserLayout::kRural, kM), area, 100 + seed).positions());
    ratio += urban / rural / 4;
  }
  EXPECT_LT(ratio, 0.5);
  EXPECT_GT(ratio, 0.3);  // but not collapsed onto the hotspot centres
}

TEST(UserPopulationTest, UrbanNearestNeighbourMatchesThomasPrediction) {
  // One hotspot: M i.i.d. daughters of N(p_c, sigma_pop^2 I) (the truncation at D, >= 2 sigma_pop
  // away, is negligible). Several hotspots with a small sigma_pop: nearly disjoint clusters of ~M /
  // C.
  const Area area;
  constexpr int kM = 2000;
  struct Case {
    int hotspots;
    double sigma;
  };
  for (const Case& k : {Case{1, 100.0}, Case{4, 25.0}}) {
    UserProcessOptions o = Options(UserLayout::kUrban, kM);
    o.num_hotspots = k.hotspots;
    o.sigma_pop_m = k.sigma;
    double mean_nn = 0.0;
    for (uint64_t seed = 1; seed <= 4; ++seed) {
      mean_nn += MeanNearestNeighbour(Make(o, area, seed).positions()) / 4;
    }
    const double predicted = k.sigma * GaussianMeanNearestNeighbour(kM / k.hotspots);
    EXPECT_NEAR(mean_nn / predicted, 1.0, 0.05) << "C = " << k.hotspots << ", sigma = " << k.sigma;
  }
}

TEST(UserPopulationTest, UrbanDaughtersSpreadSigmaPopAroundEqualWeightHotspots) {
  // A huge area removes the truncation: the squared distance to the own hotspot has mean 2 sigma^2.
  const Area area{0, 1e6, 0, 1e6};
  UserProcessOptions o = Options(UserLayout::kUrban, 20000);
  o.sigma_pop_m = 150.0;
  const UserPopulation pop = Make(o, area, 5);
  std::vector<int> counts(o.num_hotspots, 0);
  double sq = 0.0;
  for (int u = 0; u < pop.size(); ++u) {
    const int c = pop.cluster()[u];
    ASSERT_GE(c, 0);
    ASSERT_LT(c, o.num_hotspots);
    ++counts[c];
    sq += (pop.positions().col(u) - pop.reference_points().col(c)).squaredNorm();
  }
  // E = 2 sigma^2, relative standard error 1 / sqrt(M) (the squared norm is exponential).
  EXPECT_NEAR(sq / pop.size() / (2 * 150.0 * 150.0), 1.0, 4.0 / std::sqrt(20000.0));
  const double p = 1.0 / o.num_hotspots;
  for (int c = 0; c < o.num_hotspots; ++c) {
    EXPECT_NEAR(counts[c], p * pop.size(), 3 * std::sqrt(pop.size() * p * (1 - p)))
        << "hotspot " << c;
  }
}

TEST(UserPopulationTest, UrbanHotspotsStayTwoSigmaInsideAndUsersInsideD) {
  const Area area;
  UserProcessOptions o = Options(UserLayout::kUrban, 500);
  o.num_hotspots = 8;
  o.reference_speed_mps = 5.0;  // many bounces in the run below
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    UserPopulation pop = Make(o, area, seed);
    EXPECT_TRUE(Inside(pop.positions(), area));
    Rng rng(1000 + seed);
    for (int t = 0; t <= 2000; ++t) {
      const Eigen::Matrix2Xd& p = pop.reference_points();
      ASSERT_GE(p.row(0).minCoeff(), 200.0 - 1e-9);
      ASSERT_LE(p.row(0).maxCoeff(), 1800.0 + 1e-9);
      ASSERT_GE(p.row(1).minCoeff(), 200.0 - 1e-9);
      ASSERT_LE(p.row(1).maxCoeff(), 1800.0 + 1e-9);
      for (int c = 0; c < p.cols(); ++c) {
        ASSERT_NEAR(pop.reference_velocities().col(c).norm(), 5.0, 1e-9);
      }
      pop.Step(1.0, rng);
    }
  }
}

TEST(UserPopulationTest, SuburbanBackgroundShareMatchesAlpha) {
  const Area area;
  for (double alpha : {0.3, 0.7}) {
    UserProcessOptions o = Options(UserLayout::kSuburban, 20000);
    o.background_share = alpha;
    const UserPopulation pop = Make(o, area, 17);
    const int m = pop.size();
    std::vector<int> counts(o.num_clusters, 0);
    int background = 0;
    for (int c : pop.cluster()) {
      ASSERT_GE(c, -1);
      ASSERT_LT(c, o.num_clusters);
      if (c < 0) {
        ++background;
      } else {
        ++counts[c];
      }
    }
    EXPECT_NEAR(background, alpha * m, 3 * std::sqrt(m * alpha * (1 - alpha))) << "alpha " << alpha;
    const double p = (1 - alpha) / o.num_clusters;  // pi_c = 1 / C'
    for (int c = 0; c < o.num_clusters; ++c) {
      EXPECT_NEAR(counts[c], p * m, 3 * std::sqrt(m * p * (1 - p))) << "cluster " << c;
    }
  }
}

TEST(UserPopulationTest, SuburbanBackgroundIsUniformAndClustersHaveSigma) {
  const Area area;
  const UserPopulation pop = Make(Options(UserLayout::kSuburban, 40000), area, 23);
  std::vector<int> background_idx;
  for (int u = 0; u < pop.size(); ++u) {
    if (pop.cluster()[u] < 0) background_idx.push_back(u);
  }
  EXPECT_LT(UniformChiSquare(pop.positions()(Eigen::all, background_idx), area, 10), kChi2Df99Q999);

  // Cluster spread, without truncation (huge area): mean squared distance to mu_c = 2 sigma^2.
  const UserPopulation wide = Make(Options(UserLayout::kSuburban, 40000), Area{0, 1e6, 0, 1e6}, 23);
  double sq = 0.0;
  int n = 0;
  for (int u = 0; u < wide.size(); ++u) {
    const int c = wide.cluster()[u];
    if (c < 0) continue;
    sq += (wide.positions().col(u) - wide.reference_points().col(c)).squaredNorm();
    ++n;
  }
  EXPECT_NEAR(sq / n / (2 * 200.0 * 200.0), 1.0, 4.0 / std::sqrt(n));
}

TEST(UserPopulationTest, GaussMarkovAutocorrelationAndStationaryStd) {
  // vbar = 0 (rural) and an area so large that no user reaches the border in the run.
  const Area area{0, 1e8, 0, 1e8};
  struct Case {
    double alpha_m, sigma_z;
  };
  for (const Case& k : {Case{0.8, 1.0}, Case{0.5, 2.5}}) {
    UserProcessOptions o = Options(UserLayout::kRural, 1000);
    o.alpha_m = k.alpha_m;
    o.sigma_z_mps = k.sigma_z;
    UserPopulation pop = Make(o, area, 29);
    Rng rng(31);
    constexpr int kSteps = 200;
    constexpr double kDt = 1.0;
    double cross = 0.0, prev_sq = 0.0, sq = 0.0;
    long n = 0;
    int border_hits = 0;
    Eigen::Matrix2Xd v_prev = pop.velocities();
    Eigen::Matrix2Xd q_prev = pop.positions();
    for (int t = 0; t < kSteps; ++t) {
      pop.Step(kDt, rng);
      const Eigen::Matrix2Xd& q = pop.positions();
      const Eigen::Matrix2Xd& v = pop.velocities();
      for (int u = 0; u < pop.size(); ++u) {
        for (int axis = 0; axis < 2; ++axis) {
          // Without a bounce the position moved by exactly v dt.
          if (std::abs(q(axis, u) - q_prev(axis, u) - v(axis, u) * kDt) > 1e-6) ++border_hits;
          cross += v(axis, u) * v_prev(axis, u);
          prev_sq += v_prev(axis, u) * v_prev(axis, u);
          sq += v(axis, u) * v(axis, u);
          ++n;
        }
      }
      v_prev = v;
      q_prev = q;
    }
    ASSERT_EQ(border_hits, 0);
    EXPECT_NEAR(cross / prev_sq, k.alpha_m, 0.02) << "alpha_m " << k.alpha_m;
    EXPECT_NEAR(std::sqrt(sq / n) / k.sigma_z, 1.0, 0.02) << "sigma_z " << k.sigma_z;
  }
}

TEST(UserPopulationTest, ClusterUsersFollowTheirReferencePoint) {
  // RPGM: a cluster's mean velocity is vbar_c (eq. 9), so its centroid moves with p_c while the
  // background stays put. Without the (1 - alpha_m) vbar_c term the centroids would not move.
  const Area area{0, 1e6, 0, 1e6};
  UserProcessOptions o = Options(UserLayout::kSuburban, 30000);
  o.background_share = 0.25;
  o.reference_speed_mps = 2.0;
  UserPopulation pop = Make(o, area, 37);
  const int num_c = o.num_clusters;
  auto centroids = [&](const UserPopulation& p) {
    Eigen::Matrix2Xd sum = Eigen::Matrix2Xd::Zero(2, num_c + 1);  // last column: background
    Eigen::VectorXd count = Eigen::VectorXd::Zero(num_c + 1);
    for (int u = 0; u < p.size(); ++u) {
      const int c = p.cluster()[u] < 0 ? num_c : p.cluster()[u];
      sum.col(c) += p.positions().col(u);
      count(c) += 1;
    }
    for (int c = 0; c <= num_c; ++c) sum.col(c) /= count(c);
    return sum;
  };
  const Eigen::Matrix2Xd c0 = centroids(pop);
  const Eigen::Matrix2Xd p0 = pop.reference_points();
  Rng rng(41);
  for (int t = 0; t < 200; ++t) pop.Step(1.0, rng);
  const Eigen::Matrix2Xd c1 = centroids(pop);
  // Each reference moved 400 m; a user's own displacement has per-axis std ~42 m, so a cluster
  // centroid (~7,500 users) is within ~0.5 m of the reference displacement.
  for (int c = 0; c < num_c; ++c) {
    EXPECT_NEAR((pop.reference_points().col(c) - p0.col(c)).norm(), 400.0, 1e-6);
    EXPECT_LT(((c1.col(c) - c0.col(c)) - (pop.reference_points().col(c) - p0.col(c))).norm(), 5.0)
        << "cluster " << c;
  }
  EXPECT_LT((c1.col(num_c) - c0.col(num_c)).norm(), 5.0);  // background: vbar = 0
}

TEST(UserPopulationTest, InitialVelocitiesAreStationary) {
  // v_u(0) = vbar_c + N(0, sigma_z^2 I): per-cluster mean vbar_c, per-axis std sigma_z.
  UserProcessOptions o = Options(UserLayout::kUrban, 40000);
  o.reference_speed_mps = 3.0;
  o.sigma_z_mps = 1.5;
  const UserPopulation pop = Make(o, Area{}, 43);
  for (int c = 0; c < o.num_hotspots; ++c) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    double sq = 0.0;
    int n = 0;
    for (int u = 0; u < pop.size(); ++u) {
      if (pop.cluster()[u] != c) continue;
      mean += pop.velocities().col(u);
      ++n;
    }
    mean /= n;
    for (int u = 0; u < pop.size(); ++u) {
      if (pop.cluster()[u] == c) sq += (pop.velocities().col(u) - mean).squaredNorm();
    }
    EXPECT_LT((mean - pop.reference_velocities().col(c)).norm(), 4 * 1.5 / std::sqrt(n));
    EXPECT_NEAR(std::sqrt(sq / (2 * n)) / 1.5, 1.0, 0.03);
  }
}

TEST(UserPopulationTest, ReflectionIsAnExactBilliard) {
  // alpha_m = 1 freezes each velocity (eq. 9 with no noise), so every user flies straight and
  // bounces off the border: its position is the fold of q(0) + v(0) t into D and |v| never changes.
  // dt = 1e4 s folds many times in one step; dt = 1 bounces once at a time.
  const Area area{-100, 300, 50, 250};
  for (double dt : {1.0, 1e4}) {
    UserProcessOptions o = Options(UserLayout::kRural, 200);
    o.alpha_m = 1.0;
    o.sigma_z_mps = 3.0;
    UserPopulation pop = Make(o, area, 47);
    const Eigen::Matrix2Xd q0 = pop.positions();
    const Eigen::Matrix2Xd v0 = pop.velocities();
    Rng rng(53);
    for (int t = 1; t <= 300; ++t) {
      pop.Step(dt, rng);
      for (int u = 0; u < pop.size(); ++u) {
        const double time = t * dt;
        ASSERT_NEAR(pop.positions()(0, u), Fold(q0(0, u) + v0(0, u) * time, area.x_min, area.x_max),
                    1e-6)
            << "user " << u << " t " << t;
        ASSERT_NEAR(pop.positions()(1, u), Fold(q0(1, u) + v0(1, u) * time, area.y_min, area.y_max),
                    1e-6)
            << "user " << u << " t " << t;
        ASSERT_EQ(std::abs(pop.velocities()(0, u)), std::abs(v0(0, u)));
        ASSERT_EQ(std::abs(pop.velocities()(1, u)), std::abs(v0(1, u)));
      }
    }
  }
}

TEST(UserPopulationTest, UsersStayInsideDForTenThousandSteps) {
  const Area area{0, 500, 0, 300};  // small, so users hit the border often
  for (UserLayout layout : {UserLayout::kUrban, UserLayout::kSuburban, UserLayout::kRural}) {
    UserProcessOptions o = Options(layout, 140);
    o.sigma_pop_m = 50.0;
    o.cluster_sigma_m = 60.0;
    o.sigma_z_mps = 4.0;
    o.reference_speed_mps = 2.0;
    UserPopulation pop = Make(o, area, 59);
    Rng rng(61);
    bool inside = Inside(pop.positions(), area);
    for (int t = 0; t < 10000 && inside; ++t) {
      pop.Step(1.0, rng);
      inside = Inside(pop.positions(), area) && pop.velocities().allFinite();
    }
    EXPECT_TRUE(inside) << "layout " << static_cast<int>(layout);
    EXPECT_EQ(pop.size(), 140);
  }
}

TEST(UserPopulationTest, OneSeedOneTrajectoryAndSeedsDiffer) {
  for (UserLayout layout : {UserLayout::kUrban, UserLayout::kSuburban, UserLayout::kRural}) {
    const UserProcessOptions o = Options(layout, 140);
    auto run = [&](uint64_t seed, std::vector<Eigen::Matrix2Xd>* trajectory,
                   std::vector<int>* clusters) {
      Rng rng(seed);
      UserPopulation pop;
      pop.Reset(o, Area{}, rng);
      *clusters = pop.cluster();
      for (int t = 0; t < 300; ++t) {
        trajectory->push_back(pop.positions());
        trajectory->push_back(pop.velocities());
        pop.Step(1.0, rng);
      }
    };
    std::vector<Eigen::Matrix2Xd> a, b, c;
    std::vector<int> ca, cb, cc;
    run(7, &a, &ca);
    run(7, &b, &cb);
    run(8, &c, &cc);
    EXPECT_EQ(ca, cb);
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i)
      ASSERT_TRUE(a[i] == b[i]) << "snapshot " << i;  // bit-exact
    for (size_t i = 0; i < a.size(); ++i) ASSERT_FALSE(a[i] == c[i]) << "snapshot " << i;
  }
}

TEST(UserPopulationTest, ResetReplacesThePopulationAndEmptyStepIsANoOp) {
  UserPopulation pop;
  Rng rng(67);
  pop.Step(1.0, rng);  // never Reset: no users, nothing happens
  EXPECT_EQ(pop.size(), 0);
  pop.Reset(Options(UserLayout::kUrban, 120), Area{}, rng);
  EXPECT_EQ(pop.size(), 120);
  EXPECT_EQ(pop.reference_points().cols(), 4);
  pop.Reset(Options(UserLayout::kRural, 30), Area{}, rng);
  EXPECT_EQ(pop.size(), 30);
  EXPECT_EQ(static_cast<int>(pop.cluster().size()), 30);
  EXPECT_EQ(pop.reference_points().cols(), 0);
  EXPECT_EQ(pop.velocities().cols(), 30);
}

TEST(UserProcessOptionsTest, ValidateNamesTheBadField) {
  EXPECT_TRUE(Validate(UserProcessOptions{}).ok());
  struct Case {
    const char* field;
    void (*spoil)(UserProcessOptions*);
  };
  const Case cases[] = {
      {"layout", [](UserProcessOptions* o) { o->layout = static_cast<UserLayout>(7); }},
      {"num_users", [](UserProcessOptions* o) { o->num_users = 0; }},
      {"num_hotspots", [](UserProcessOptions* o) { o->num_hotspots = 0; }},
      {"sigma_pop_m", [](UserProcessOptions* o) { o->sigma_pop_m = 0.0; }},
      {"sigma_pop_m", [](UserProcessOptions* o) { o->sigma_pop_m = std::nan(""); }},
      {"background_share", [](UserProcessOptions* o) { o->background_share = 1.5; }},
      {"background_share", [](UserProcessOptions* o) { o->background_share = -0.1; }},
      {"num_clusters", [](UserProcessOptions* o) { o->num_clusters = -1; }},
      {"cluster_sigma_m", [](UserProcessOptions* o) { o->cluster_sigma_m = -5.0; }},
      {"cluster_sigma_m",
       [](UserProcessOptions* o) { o->cluster_sigma_m = std::numeric_limits<double>::infinity(); }},
      {"alpha_m", [](UserProcessOptions* o) { o->alpha_m = 1.01; }},
      {"alpha_m", [](UserProcessOptions* o) { o->alpha_m = std::nan(""); }},
      {"sigma_z_mps", [](UserProcessOptions* o) { o->sigma_z_mps = -1.0; }},
      {"reference_speed_mps", [](UserProcessOptions* o) { o->reference_speed_mps = -0.5; }},
  };
  for (const Case& k : cases) {
    UserProcessOptions o;
    k.spoil(&o);
    const absl::Status s = Validate(o);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << k.field;
    EXPECT_NE(s.message().find(k.field), std::string::npos) << s.message();
  }
  // Boundary values are valid.
  UserProcessOptions edge;
  edge.background_share = 1.0;
  edge.alpha_m = 0.0;
  edge.sigma_z_mps = 0.0;
  edge.reference_speed_mps = 0.0;
  EXPECT_TRUE(Validate(edge).ok());
}

TEST(UserProcessOptionsTest, ValidateAreaNamesTheBadBound) {
  EXPECT_TRUE(Validate(Area{}).ok());
  EXPECT_NE(Validate(Area{10, 10, 0, 5}).message().find("x_max"), std::string::npos);
  EXPECT_NE(Validate(Area{0, 10, 5, 1}).message().find("y_max"), std::string::npos);
  EXPECT_NE(Validate(Area{std::nan(""), 10, 0, 5}).message().find("x_min"), std::string::npos);
  EXPECT_EQ(Validate(Area{0, 10, 0, std::numeric_limits<double>::infinity()}).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::env
