#include "core/align/temporal_projection.h"

#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/QR>

#include "tests/unit/align/test_vectors.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::DotRounding;
using scfl::testing::Tol;
using testing::RandomVector;
using testing::Vec2;

AnchorMemory MemoryOf(const std::vector<Vector>& anchors) {
  AnchorMemory memory;
  for (size_t j = 0; j < anchors.size(); ++j) {
    EXPECT_TRUE(memory.Add("task" + std::to_string(j), anchors[j]).ok());
  }
  return memory;
}

ProjectionSummary Project(const AnchorMemory& memory, const Vector& u, ProjectionMode mode,
                          Scalar beta = 1.0) {
  absl::StatusOr<ProjectionSummary> s = ProjectUpdate(memory, u, {.mode = mode, .beta = beta});
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *s : ProjectionSummary{};
}

TEST(TemporalProjectionTest, SequentialRemovesTheConflictWithOneAnchor) {
  Rng rng(51);
  for (int trial = 0; trial < 10; ++trial) {
    const Vector a = RandomVector(rng, 1000);
    const Vector u = -0.7 * a + RandomVector(rng, 1000);
    const AnchorMemory memory = MemoryOf({a});
    const Vector a_stored = memory.AsMatrix().col(0);  // the float32 anchor actually used
    ASSERT_LT(a_stored.dot(u), 0.0);
    const ProjectionSummary s = Project(memory, u, ProjectionMode::kSequential);
    EXPECT_EQ(s.num_projections, 1);
    const Scalar dot = a_stored.dot(s.u);
    // float32: 2 DotRounding(P) = 3.8e-6 of |a| |u| (P = 1000): the residual carries the rounding
    // of the coefficient's a . u and of this check's a . u'; unprojected, a . u is -0.57 |a| |u|.
    const double scale = a_stored.norm() * u.norm();
    EXPECT_GE(dot, -Tol(1e-9, 2 * DotRounding(1000)) * scale);
    EXPECT_LE(std::abs(dot), Tol(1e-12, 2 * DotRounding(1000)) * scale);  // eq. 22: orthogonal
    // The change is the component along a, of length |a . u| / |a|. float32: DotRounding(P) |u|,
    // the rounding of a . u divided by |a|.
    EXPECT_NEAR((s.u - u).norm(), -a_stored.dot(u) / a_stored.norm(),
                Tol(1e-10, DotRounding(1000)) * u.norm());
    ASSERT_EQ(s.dot_before.size(), 1u);
    EXPECT_DOUBLE_EQ(s.dot_before[0], a_stored.dot(u));
    EXPECT_DOUBLE_EQ(s.dot_after[0], dot);
  }
}

TEST(TemporalProjectionTest, NothingConflictingLeavesTheUpdateUnchanged) {
  Rng rng(52);
  const Vector u = RandomVector(rng, 500);
  std::vector<Vector> anchors;
  for (int j = 0; j < 3; ++j) anchors.push_back(0.5 * u + RandomVector(rng, 500));
  const AnchorMemory memory = MemoryOf(anchors);
  ASSERT_TRUE((memory.AsMatrix().transpose() * u).minCoeff() > 0.0);
  for (ProjectionMode mode :
       {ProjectionMode::kSequential, ProjectionMode::kExact, ProjectionMode::kSoft}) {
    const ProjectionSummary s = Project(memory, u, mode, 0.5);
    EXPECT_TRUE(BitEqual(s.u, u)) << static_cast<int>(mode);
    EXPECT_EQ(s.num_projections, 0);
    EXPECT_EQ(s.dot_before, s.dot_after);
  }
  EXPECT_TRUE(BitEqual(Project(AnchorMemory(), u, ProjectionMode::kExact).u, u));
}

TEST(TemporalProjectionTest, ExactSatisfiesEveryConstraintInHighDimension) {
  Rng rng(53);
  const Eigen::Index p = 1000;
  int total_active = 0;
  for (int trial = 0; trial < 20; ++trial) {
    // Five correlated anchors, all in conflict with u, so several constraints end up active.
    const Vector base = RandomVector(rng, p);
    std::vector<Vector> anchors;
    for (int j = 0; j < 5; ++j) anchors.push_back(base + 0.8 * RandomVector(rng, p));
    const Vector u = -0.6 * base + RandomVector(rng, p);
    const AnchorMemory memory = MemoryOf(anchors);
    const Matrix& a = memory.AsMatrix();
    ASSERT_LT((a.transpose() * u).maxCoeff(), 0.0) << "every anchor conflicts";

    const ProjectionSummary s = Project(memory, u, ProjectionMode::kExact);
    ASSERT_EQ(s.multipliers.size(), 5u);
    const Vector v = Eigen::Map<const Vector>(s.multipliers.data(), 5);
    const Vector w = a.transpose() * s.u;
    // float32: the constraints to 2 DotRounding(P) = 3.8e-6 of |a_j| |u| (P = 1000), as in
    // SequentialRemovesTheConflictWithOneAnchor; without the projection they are violated by
    // ~0.4 |a_j| |u|.
    const double feasible = Tol(1e-9, 2 * DotRounding(p));
    for (int j = 0; j < 5; ++j) {
      const Scalar scale = a.col(j).norm() * u.norm();
      // Primal feasible, dual feasible, complementary slackness.
      EXPECT_GE(w(j), -feasible * scale) << "trial " << trial << " anchor " << j;
      EXPECT_GE(v(j), 0.0);
      EXPECT_LE(std::abs(v(j) * w(j)), feasible * scale * std::abs(v(j)) + 1e-300);
      EXPECT_DOUBLE_EQ(s.dot_after[j], w(j));
    }
    // Stationarity: u' - u = A v. With the three above, u' is THE minimiser (convex QP, KKT).
    // float32: 2 DotRounding(P) = 3.8e-6: u' is formed as a Gram-Schmidt residual and v by a
    // triangular solve, each from P-term dot products; the sequential answer is off by > 0.15.
    EXPECT_LE((s.u - u - a * v).norm(), Tol(1e-12, 2 * DotRounding(p)) * u.norm());
    total_active += s.num_projections;
  }
  EXPECT_GT(total_active, 20) << "the cases should exercise more than one active anchor";
}

// The projection onto the cone {x : A^T x >= 0} is the projection onto the subspace
// {x : a_j . x = 0, j in S} of some subset S, and every such projection that is feasible is a
// candidate; so the feasible candidate nearest u is the exact answer. Computed in double from the
// network-precision inputs whatever Scalar is, so that its feasibility test to 1e-12 decides
// between the candidates (a float32 candidate misses its constraints by ~1e-7 |a| |u|).
Eigen::VectorXd BruteForceConeProjection(const Eigen::MatrixXd& a, const Eigen::VectorXd& u) {
  const int m = static_cast<int>(a.cols());
  Eigen::VectorXd best = Eigen::VectorXd::Zero(u.size());
  double best_dist = u.norm();  // x = 0 is always feasible
  for (int mask = 0; mask < (1 << m); ++mask) {
    std::vector<int> idx;
    for (int j = 0; j < m; ++j) {
      if (mask & (1 << j)) idx.push_back(j);
    }
    Eigen::VectorXd x = u;
    if (!idx.empty()) {
      Eigen::MatrixXd a_s(a.rows(), static_cast<Eigen::Index>(idx.size()));
      for (size_t q = 0; q < idx.size(); ++q) a_s.col(q) = a.col(idx[q]);
      x = u - a_s * a_s.completeOrthogonalDecomposition().solve(u);
    }
    const Eigen::VectorXd w = a.transpose() * x;
    bool feasible = true;
    for (int j = 0; j < m; ++j) feasible &= w(j) >= -1e-12 * a.col(j).norm() * u.norm();
    if (feasible && (x - u).norm() < best_dist) {
      best_dist = (x - u).norm();
      best = x;
    }
  }
  return best;
}

TEST(TemporalProjectionTest, ExactMatchesBruteForceInLowDimension) {
  // Few dimensions, up to six anchors (often more anchors than dimensions): the active set has to
  // change, constraints enter and leave, so every branch of the active-set method is exercised.
  Rng rng(57);
  for (int trial = 0; trial < 400; ++trial) {
    const Eigen::Index p = 2 + static_cast<Eigen::Index>(rng.UniformInt(3));
    const int m = 1 + static_cast<int>(rng.UniformInt(6));
    const Vector base = RandomVector(rng, p);
    std::vector<Vector> anchors;
    for (int j = 0; j < m; ++j) {
      const Scalar along = rng.Uniform(-1.0, 2.0);
      anchors.push_back(along * base + rng.Uniform(0.01, 1.0) * RandomVector(rng, p));
    }
    const Vector u = RandomVector(rng, p) - rng.Uniform(0.0, 2.0) * base;
    const AnchorMemory memory = MemoryOf(anchors);
    const Eigen::VectorXd expected =
        BruteForceConeProjection(memory.AsMatrix().cast<double>(), u.cast<double>());
    const ProjectionSummary s = Project(memory, u, ProjectionMode::kExact);
    // float32: 16 eps = 1e-6 (eps = 6e-8). With P <= 4 every dot product and Gram-Schmidt step
    // rounds to a few eps of |a| |u|; every other candidate (another active set) is >= 1.8e-3 |u|
    // away on these cases.
    EXPECT_LE((s.u.cast<double>() - expected).norm(), Tol(1e-9, 1e-6) * u.norm())
        << "trial " << trial << " p " << p << " m " << m;
  }
}

TEST(TemporalProjectionTest, ExactHandlesNumericallyDependentAnchors) {
  // Duplicated and opposite anchors (exactly, as stored), and more anchors than dimensions:
  // anchors that Gram-Schmidt leaves only a rounding residual of must count as dependent (in
  // float32 that residual is ~1e-7 |a|, not ~1e-16 |a|), or their noise becomes a basis
  // direction: wrong answers (off by O(|u|)) and no convergence. Checked against the double brute
  // force for P <= 4 and on feasibility for P = 200. (Combinations of earlier anchors would be
  // rounded to float32, so only nearly dependent: ill-conditioned even in double.)
  Rng rng(58);
  for (int trial = 0; trial < 300; ++trial) {
    const bool small = trial % 2 == 0;
    const Eigen::Index p = small ? 2 + static_cast<Eigen::Index>(rng.UniformInt(3)) : 200;
    const int m = 2 + static_cast<int>(rng.UniformInt(5));
    const Vector base = RandomVector(rng, p);
    std::vector<Vector> anchors = {base + rng.Uniform(0.01, 1.0) * RandomVector(rng, p)};
    for (int j = 1; j < m; ++j) {
      const Vector earlier = anchors[rng.UniformInt(j)];
      switch (rng.UniformInt(3)) {
        case 0: anchors.push_back(earlier); break;   // duplicate
        case 1: anchors.push_back(-earlier); break;  // opposite
        default: anchors.push_back(base + rng.Uniform(0.01, 1.0) * RandomVector(rng, p));
      }
    }
    const Vector u = RandomVector(rng, p) - rng.Uniform(0.0, 2.0) * base;
    const AnchorMemory memory = MemoryOf(anchors);
    absl::StatusOr<ProjectionSummary> s =
        ProjectUpdate(memory, u, {.mode = ProjectionMode::kExact});
    ASSERT_TRUE(s.ok()) << s.status() << " trial " << trial;
    const Matrix& a = memory.AsMatrix();
    const Vector w = a.transpose() * s->u;
    for (int j = 0; j < m; ++j) {
      // float32: 2 DotRounding(P), as in ExactSatisfiesEveryConstraintInHighDimension.
      EXPECT_GE(w(j), -Tol(1e-9, 2 * DotRounding(p)) * a.col(j).norm() * u.norm())
          << "trial " << trial << " anchor " << j;
    }
    if (small) {
      const Eigen::VectorXd expected = BruteForceConeProjection(a.cast<double>(), u.cast<double>());
      // float32: 16 eps, as in ExactMatchesBruteForceInLowDimension.
      EXPECT_LE((s->u.cast<double>() - expected).norm(), Tol(1e-9, 1e-6) * u.norm())
          << "trial " << trial << " p " << p << " m " << m;
    }
  }
}

TEST(TemporalProjectionTest, ExactIsTheMinimiserOfAKnownTwoDimensionalCase) {
  // Cone {x >= 0, x >= y}; u = (-1, 2) violates both. Its projection is (0.5, 0.5) (onto the ray
  // x = y), with only a2 active: u' = u + 1.5 a2. The paper's sequential scheme gives (1, 1).
  const AnchorMemory memory = MemoryOf({Vec2(1, 0), Vec2(1, -1)});
  const Vector u = Vec2(-1, 2);
  const ProjectionSummary exact = Project(memory, u, ProjectionMode::kExact);
  // float32: 8 eps = 5e-7 (eps = 6e-8): a few roundings of two-term products and of the
  // normalisation by |a_2| = sqrt(2); the sequential answer is 0.5 away.
  const double tol = Tol(1e-14, 8 * 6e-8);
  EXPECT_NEAR(exact.u(0), 0.5, tol);
  EXPECT_NEAR(exact.u(1), 0.5, tol);
  EXPECT_EQ(exact.num_projections, 1);
  EXPECT_NEAR(exact.multipliers[0], 0.0, tol);
  EXPECT_NEAR(exact.multipliers[1], 1.5, Tol(1e-14, 1.5 * 8 * 6e-8));  // relative to 1.5
  const ProjectionSummary seq = Project(memory, u, ProjectionMode::kSequential);
  EXPECT_NEAR(seq.u(0), 1.0, tol);
  EXPECT_NEAR(seq.u(1), 1.0, tol);
  EXPECT_LT((exact.u - u).norm(), (seq.u - u).norm());
}

TEST(TemporalProjectionTest, SequentialCanLeaveAnEarlierConstraintViolated) {
  // a1 = (1, 0), a2 = (-1, 1), u = (-1, -1). Sequential: a1 gives (0, -1), then a2 gives
  // (-0.5, -0.5), which violates a1 again (a1 . u = -0.5). Exact: the cone {x >= 0, y >= x} is
  // nearest u at its apex, u' = (0, 0), which satisfies both. This is why kExact exists.
  const AnchorMemory memory = MemoryOf({Vec2(1, 0), Vec2(-1, 1)});
  const Vector u = Vec2(-1, -1);
  const ProjectionSummary seq = Project(memory, u, ProjectionMode::kSequential);
  EXPECT_EQ(seq.num_projections, 2);
  EXPECT_NEAR(seq.u(0), -0.5, 1e-15);
  EXPECT_NEAR(seq.u(1), -0.5, 1e-15);
  EXPECT_LT(seq.dot_after[0], -0.4);  // the earlier constraint is violated
  const ProjectionSummary exact = Project(memory, u, ProjectionMode::kExact);
  EXPECT_NEAR(exact.u(0), 0.0, 1e-15);
  EXPECT_NEAR(exact.u(1), 0.0, 1e-15);
  EXPECT_GE(exact.dot_after[0], -1e-15);
  EXPECT_GE(exact.dot_after[1], -1e-15);
  EXPECT_EQ(exact.num_projections, 2);
}

TEST(TemporalProjectionTest, ExactEqualsSequentialForOneAnchor) {
  Rng rng(54);
  const Vector a = RandomVector(rng, 300);
  const Vector u = -a + RandomVector(rng, 300);
  const AnchorMemory memory = MemoryOf({a});
  const Vector seq = Project(memory, u, ProjectionMode::kSequential).u;
  const Vector exact = Project(memory, u, ProjectionMode::kExact).u;
  // float32: 2 DotRounding(P) = 2.1e-6 (P = 300): eq. 22 and the Gram-Schmidt residual each round
  // a . u; without projection they would differ by |a . u| / |a| ~ 0.7 |u|.
  EXPECT_LE((seq - exact).norm(), Tol(1e-12, 2 * DotRounding(300)) * u.norm());
}

TEST(TemporalProjectionTest, SoftScalesTheRemovedComponent) {
  Rng rng(55);
  const Vector a = RandomVector(rng, 300);
  const Vector u = -a + RandomVector(rng, 300);
  const AnchorMemory memory = MemoryOf({a});
  EXPECT_TRUE(BitEqual(Project(memory, u, ProjectionMode::kSoft, 1.0).u,
                       Project(memory, u, ProjectionMode::kSequential).u));
  const ProjectionSummary half = Project(memory, u, ProjectionMode::kSoft, 0.5);
  // float32: 2 DotRounding(P) |a| |u| (P = 300): a . u' = d - 0.5 d cancels half of d, so it
  // carries the rounding of the two dot products at the size of |a| |u| (|d| = 0.7 |a| |u|);
  // beta = 1 or 0 would be off by 0.5 |d|.
  EXPECT_NEAR(half.dot_after[0], 0.5 * half.dot_before[0],
              Tol(1e-12 * std::abs(half.dot_before[0]),
                  2 * DotRounding(300) * a.norm() * u.norm()));
  const ProjectionSummary off = Project(memory, u, ProjectionMode::kSoft, 0.0);
  EXPECT_TRUE(BitEqual(off.u, u));
  EXPECT_EQ(off.num_projections, 0);
}

TEST(TemporalProjectionTest, AdamStepConventionProtectsTheStepTaken) {
  // The caller projects u = -dtheta / lr and applies dtheta' = -lr u'; then a . dtheta' = 0.
  Rng rng(56);
  const Vector a = RandomVector(rng, 400);
  const Scalar lr = 3e-4;
  const Vector dtheta = lr * (0.5 * a + RandomVector(rng, 400));  // raises the old loss
  const AnchorMemory memory = MemoryOf({a});
  const Vector a_stored = memory.AsMatrix().col(0);
  ASSERT_GT(a_stored.dot(dtheta), 0.0);
  const ProjectionSummary s = Project(memory, -dtheta / lr, ProjectionMode::kSequential);
  const Vector applied = -lr * s.u;
  // float32: 2 DotRounding(P) = 2.4e-6 (P = 400), the residual of eq. 22 as in
  // SequentialRemovesTheConflictWithOneAnchor (the factors -1 / lr and -lr round once each); the
  // unprojected step has a . dtheta = 0.45 |a| |dtheta|.
  EXPECT_LE(std::abs(a_stored.dot(applied)),
            Tol(1e-12, 2 * DotRounding(400)) * a_stored.norm() * dtheta.norm());
}

TEST(TemporalProjectionTest, RejectsBadInput) {
  const AnchorMemory memory = MemoryOf({Vec2(1, 0)});
  EXPECT_EQ(ProjectUpdate(memory, Vector::Ones(3)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ProjectUpdate(memory, Vec2(std::nan(""), 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ProjectUpdate(memory, Vector()).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ProjectUpdate(memory, Vec2(-1, 0), {.mode = ProjectionMode::kSoft, .beta = 1.5})
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::align
