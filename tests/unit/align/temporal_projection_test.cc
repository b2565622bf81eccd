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
    EXPECT_GE(dot, -1e-9 * a_stored.norm() * u.norm());
    EXPECT_LE(std::abs(dot), 1e-12 * a_stored.norm() * u.norm());  // eq. 22 makes it orthogonal
    // The change is the component along a, of length |a . u| / |a|.
    EXPECT_NEAR((s.u - u).norm(), -a_stored.dot(u) / a_stored.norm(), 1e-10 * u.norm());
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
    for (int j = 0; j < 5; ++j) {
      const Scalar scale = a.col(j).norm() * u.norm();
      EXPECT_GE(w(j), -1e-9 * scale) << "trial " << trial << " anchor " << j;    // primal feasible
      EXPECT_GE(v(j), 0.0);                                                      // dual feasible
      EXPECT_LE(std::abs(v(j) * w(j)), 1e-9 * scale * std::abs(v(j)) + 1e-300);  // slackness
      EXPECT_DOUBLE_EQ(s.dot_after[j], w(j));
    }
    // Stationarity: u' - u = A v. With the three above, u' is THE minimiser (convex QP, KKT).
    EXPECT_LE((s.u - u - a * v).norm(), 1e-12 * u.norm());
    total_active += s.num_projections;
  }
  EXPECT_GT(total_active, 20) << "the cases should exercise more than one active anchor";
}

// The projection onto the cone {x : A^T x >= 0} is the projection onto the subspace
// {x : a_j . x = 0, j in S} of some subset S, and every such projection that is feasible is a
// candidate; so the feasible candidate nearest u is the exact answer.
Vector BruteForceConeProjection(const Matrix& a, const Vector& u) {
  const int m = static_cast<int>(a.cols());
  Vector best = Vector::Zero(u.size());
  Scalar best_dist = u.norm();  // x = 0 is always feasible
  for (int mask = 0; mask < (1 << m); ++mask) {
    std::vector<int> idx;
    for (int j = 0; j < m; ++j) {
      if (mask & (1 << j)) idx.push_back(j);
    }
    Vector x = u;
    if (!idx.empty()) {
      Matrix a_s(a.rows(), static_cast<Eigen::Index>(idx.size()));
      for (size_t q = 0; q < idx.size(); ++q) a_s.col(q) = a.col(idx[q]);
      x = u - a_s * a_s.completeOrthogonalDecomposition().solve(u);
    }
    const Vector w = a.transpose() * x;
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
    const Vector expected = BruteForceConeProjection(memory.AsMatrix(), u);
    const ProjectionSummary s = Project(memory, u, ProjectionMode::kExact);
    EXPECT_LE((s.u - expected).norm(), 1e-9 * u.norm())
        << "trial " << trial << " p " << p << " m " << m;
  }
}

TEST(TemporalProjectionTest, ExactIsTheMinimiserOfAKnownTwoDimensionalCase) {
  // Cone {x >= 0, x >= y}; u = (-1, 2) violates both. Its projection is (0.5, 0.5) (onto the ray
  // x = y), with only a2 active: u' = u + 1.5 a2. The paper's sequential scheme gives (1, 1).
  const AnchorMemory memory = MemoryOf({Vec2(1, 0), Vec2(1, -1)});
  const Vector u = Vec2(-1, 2);
  const ProjectionSummary exact = Project(memory, u, ProjectionMode::kExact);
  EXPECT_NEAR(exact.u(0), 0.5, 1e-14);
  EXPECT_NEAR(exact.u(1), 0.5, 1e-14);
  EXPECT_EQ(exact.num_projections, 1);
  EXPECT_NEAR(exact.multipliers[0], 0.0, 1e-14);
  EXPECT_NEAR(exact.multipliers[1], 1.5, 1e-14);
  const ProjectionSummary seq = Project(memory, u, ProjectionMode::kSequential);
  EXPECT_NEAR(seq.u(0), 1.0, 1e-14);
  EXPECT_NEAR(seq.u(1), 1.0, 1e-14);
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
  EXPECT_LE((seq - exact).norm(), 1e-12 * u.norm());
}

TEST(TemporalProjectionTest, SoftScalesTheRemovedComponent) {
  Rng rng(55);
  const Vector a = RandomVector(rng, 300);
  const Vector u = -a + RandomVector(rng, 300);
  const AnchorMemory memory = MemoryOf({a});
  EXPECT_TRUE(BitEqual(Project(memory, u, ProjectionMode::kSoft, 1.0).u,
                       Project(memory, u, ProjectionMode::kSequential).u));
  const ProjectionSummary half = Project(memory, u, ProjectionMode::kSoft, 0.5);
  EXPECT_NEAR(half.dot_after[0], 0.5 * half.dot_before[0], 1e-12 * std::abs(half.dot_before[0]));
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
  EXPECT_LE(std::abs(a_stored.dot(applied)), 1e-12 * a_stored.norm() * dtheta.norm());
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
