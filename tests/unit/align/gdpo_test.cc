#include "core/align/gdpo.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tests/unit/align/test_vectors.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::DotRounding;
using testing::RandomMatrix;
using testing::RandomVector;
using scfl::testing::Tol;

// K = 5 objective gradients g_k = z_k + c_k d sharing a direction d with signs (+ - + - +), so
// every pair of opposite sign conflicts (6 of the 10 pairs).
Matrix ConflictingGradients(Rng& rng, Eigen::Index p) {
  const Vector d = RandomVector(rng, p);
  const Scalar c[5] = {3.0, -2.0, 1.5, -1.0, 2.5};
  Matrix g = RandomMatrix(rng, p, 5);
  for (int k = 0; k < 5; ++k) g.col(k) += c[k] * d;
  return g;
}

// PCGrad written out independently: each g_k projected against the original g_j in `order`.
Vector ReferencePcGrad(const Matrix& g, const std::vector<int>& order, Scalar eps) {
  Vector sum = Vector::Zero(g.rows());
  for (int k = 0; k < g.cols(); ++k) {
    Vector gk = g.col(k);
    for (int j : order) {
      if (j == k) continue;
      const Vector gj = g.col(j);
      const Scalar dot = gk.dot(gj);
      if (dot < 0) gk = gk - dot / (gj.squaredNorm() + eps) * gj;
    }
    sum += gk;
  }
  return sum;
}

// The projected copies g_{i,k} as P-vectors: the original gradients times the summary's projection.
Matrix Projected(const Matrix& g, const ConflictSummary& s) { return g * s.projection; }

TEST(ResolveConflictsTest, TwoObjectivesBecomeOrthogonal) {
  Rng rng(11);
  const Vector g1 = RandomVector(rng, 1000);
  Matrix g(1000, 2);
  g.col(0) = g1;
  g.col(1) = -0.5 * g1 + RandomVector(rng, 1000);
  ASSERT_LT(g.col(0).dot(g.col(1)), 0.0);

  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng, {.epsilon = 0.0});
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->num_conflicting_pairs, 1);
  EXPECT_EQ(s->num_projections, 2);
  EXPECT_EQ(s->last_projected_on, (std::vector<int>{1, 0}));
  // float32: 2 DotRounding(P) = 3.8e-6: the projection coefficient's dot products and this
  // check's own; an unprojected copy keeps its cosine of ~-0.4.
  for (int k = 0; k < 2; ++k) {
    const Vector pk = Projected(g, *s).col(k);
    const Vector gj = g.col(1 - k);
    EXPECT_LE(std::abs(pk.dot(gj)), Tol(1e-12, 2 * DotRounding(1000)) * pk.norm() * gj.norm())
        << "k = " << k;
  }
  // float32: 16 eps = 1e-6, two float products (g times the 2 x 2 projection) and a sum per entry.
  EXPECT_LE((s->g - (Projected(g, *s).col(0) + Projected(g, *s).col(1))).norm(),
            Tol(1e-12, 1e-6) * s->g.norm());
}

TEST(ResolveConflictsTest, EpsilonLeavesTheKnownResidual) {
  // With eps > 0 the projected copy keeps d eps / (|g_j|^2 + eps) of the dot product d (eq. 18).
  Rng rng(12);
  Matrix g = 1e-4 * RandomMatrix(rng, 200, 2);  // |g_j|^2 ~ 2e-6, so eps = 1e-8 is visible
  g.col(1) -= 0.8 * g.col(0);
  const Scalar d = g.col(0).dot(g.col(1));
  ASSERT_LT(d, 0.0);
  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng);
  ASSERT_TRUE(s.ok()) << s.status();
  const Scalar expected = d * kGdpoEpsilon / (g.col(1).squaredNorm() + kGdpoEpsilon);
  // float32: DotRounding(P) |g_0| |g_1| absolute (~2e-12, 4e-4 of the residual): the residual is
  // what the projection leaves of d, 0.3% of it, so it carries the rounding of the P = 200 term
  // dot products at the size of d, not of the residual; eps = 0 (no residual) is off by 100%.
  EXPECT_NEAR(Projected(g, *s).col(0).dot(g.col(1)), expected,
              Tol(1e-6 * std::abs(expected),
                  DotRounding(200) * g.col(0).norm() * g.col(1).norm()));
}

TEST(ResolveConflictsTest, FiveObjectivesOrthogonalToLastProjection) {
  Rng rng(13);
  for (int trial = 0; trial < 5; ++trial) {
    const Matrix g = ConflictingGradients(rng, 1000);
    absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng, {.epsilon = 0.0});
    ASSERT_TRUE(s.ok()) << s.status();
    EXPECT_EQ(s->num_conflicting_pairs, 6);
    EXPECT_GE(s->num_projections, 6);
    for (int k = 0; k < 5; ++k) {
      const int j = s->last_projected_on[k];
      ASSERT_GE(j, 0) << "objective " << k << " conflicts with some other one";
      ASSERT_NE(j, k);
      const Vector pk = Projected(g, *s).col(k);
      // float32: 2 DotRounding(P), as in TwoObjectivesBecomeOrthogonal.
      EXPECT_LE(std::abs(pk.dot(g.col(j))),
                Tol(1e-12, 2 * DotRounding(1000)) * pk.norm() * g.col(j).norm())
          << "trial " << trial << " k " << k << " j " << j;
    }
  }
}

TEST(ResolveConflictsTest, PermutationIsFreshAndApplied) {
  Rng data_rng(14);
  const Matrix g = ConflictingGradients(data_rng, 300);
  Rng rng(15);
  std::set<std::vector<int>> orders;
  std::vector<Vector> results;
  for (int call = 0; call < 20; ++call) {
    absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng);
    ASSERT_TRUE(s.ok()) << s.status();
    std::vector<int> sorted = s->order;
    std::sort(sorted.begin(), sorted.end());
    ASSERT_EQ(sorted, (std::vector<int>{0, 1, 2, 3, 4})) << "order must be a permutation";
    orders.insert(s->order);
    // The reported order is the one applied: an independent PCGrad with it gives the same g_i.
    // float32: 2 DotRounding(P) = 2e-6: ResolveConflicts projects with Gram-matrix coefficients,
    // the reference on the P-vectors, each projection's coefficient rounded as a P-term dot product
    // on both sides; another order than the reported one changes g_i by > 1e-2.
    const Vector ref = ReferencePcGrad(g, s->order, kGdpoEpsilon);
    EXPECT_LE((s->g - ref).norm(), Tol(1e-12, 2 * DotRounding(300)) * ref.norm())
        << "call " << call;
    results.push_back(s->g);
  }
  EXPECT_GT(orders.size(), 1u);
  bool some_result_differs = false;
  for (const Vector& r : results) some_result_differs |= (r - results.front()).norm() > 1e-9;
  EXPECT_TRUE(some_result_differs) << "the order must change the result on this input";
}

TEST(ResolveConflictsTest, NoConflictIsExactlyThePlainSum) {
  Rng rng(16);
  const Matrix g = RandomMatrix(rng, 500, 5).cwiseAbs();  // all dot products positive
  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->num_conflicting_pairs, 0);
  EXPECT_EQ(s->num_projections, 0);
  EXPECT_TRUE(BitEqual(s->projection, Matrix(Matrix::Identity(5, 5))));
  EXPECT_TRUE(BitEqual(s->coefficients, Vector(Vector::Ones(5))));
  Vector sum = g.col(0);
  for (int k = 1; k < 5; ++k) sum += g.col(k);
  EXPECT_TRUE(BitEqual(s->g, sum));
  absl::StatusOr<ConflictSummary> plain = ResolveConflicts(g, rng, {.resolve_conflicts = false});
  ASSERT_TRUE(plain.ok()) << plain.status();
  EXPECT_TRUE(BitEqual(s->g, plain->g));
}

TEST(ResolveConflictsTest, AblationSumsConflictingGradientsUnprojected) {
  Rng rng(17);
  const Matrix g = ConflictingGradients(rng, 100);
  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng, {.resolve_conflicts = false});
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->num_conflicting_pairs, 6);  // still diagnosed
  EXPECT_EQ(s->num_projections, 0);
  EXPECT_TRUE(s->order.empty());
  // float32: 16 eps = 1e-6, five terms summed per entry in another order.
  EXPECT_LE((s->g - g.rowwise().sum()).norm(), Tol(1e-12, 1e-6) * s->g.norm());
}

TEST(ResolveConflictsTest, HandMadeTwoDimensionalExample) {
  // g1 = (1, 0), g2 = (-1, 1): g1.g2 = -1.
  // g1 <- g1 - (-1 / 2) g2 = (0.5, 0.5);  g2 <- g2 - (-1 / 1) g1 = (0, 1);  g = (0.5, 1.5).
  Matrix g(2, 2);
  // clang-format off
  g << 1.0, -1.0,
       0.0, 1.0;
  // clang-format on
  Rng rng(18);
  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng, {.epsilon = 0.0});
  ASSERT_TRUE(s.ok()) << s.status();
  // To 4 ulps of Scalar (the cosines are 1 / sqrt(2) only to rounding).
  EXPECT_SCALAR_EQ(Projected(g, *s)(0, 0), 0.5);
  EXPECT_SCALAR_EQ(Projected(g, *s)(1, 0), 0.5);
  EXPECT_SCALAR_EQ(Projected(g, *s)(0, 1), 0.0);
  EXPECT_SCALAR_EQ(Projected(g, *s)(1, 1), 1.0);
  EXPECT_SCALAR_EQ(s->g(0), 0.5);
  EXPECT_SCALAR_EQ(s->g(1), 1.5);
  EXPECT_SCALAR_EQ(s->cosine_before(0, 1), -1.0 / std::sqrt(2.0));
  EXPECT_SCALAR_EQ(s->cosine_before(1, 0), -1.0 / std::sqrt(2.0));
  EXPECT_SCALAR_EQ(s->cosine_before(0, 0), 1.0);
  // The default eps moves the answer by O(eps) only.
  absl::StatusOr<ConflictSummary> d = ResolveConflicts(g, rng);
  ASSERT_TRUE(d.ok());
  EXPECT_NEAR(d->g(0), 0.5, 1e-7);
  EXPECT_NEAR(d->g(1), 1.5, 1e-7);
}

TEST(ResolveConflictsTest, GramSpaceAgreesWithTheDirectProjectionsToRounding) {
  // The coefficient form, fed a Gram matrix computed another way (Eigen's g^T g), gives the same
  // order, decisions and g_i as PCGrad written out on the P-vectors (ReferencePcGrad).
  Rng data_rng(20);
  for (int trial = 0; trial < 10; ++trial) {
    const Matrix g = ConflictingGradients(data_rng, 2000);
    Rng a(100 + trial), b(100 + trial);
    absl::StatusOr<ConflictSummary> direct = ResolveConflicts(g, a);
    absl::StatusOr<ConflictSummary> gram = ResolveConflictsInGramSpace(g.transpose() * g, b);
    ASSERT_TRUE(direct.ok() && gram.ok());
    EXPECT_EQ(direct->order, gram->order);
    EXPECT_EQ(direct->num_projections, gram->num_projections);
    EXPECT_EQ(direct->last_projected_on, gram->last_projected_on);
    // float32: 2 DotRounding(P) = 5.4e-6, as in PermutationIsFreshAndApplied.
    const double tol = Tol(1e-12, 2 * DotRounding(2000));
    const Vector ref = ReferencePcGrad(g, direct->order, kGdpoEpsilon);
    EXPECT_LE((direct->g - ref).norm(), tol * ref.norm()) << "trial " << trial;
    EXPECT_LE((g * gram->coefficients - ref).norm(), tol * ref.norm()) << "trial " << trial;
    EXPECT_TRUE(gram->g.size() == 0) << "the Gram-space form never forms a P-vector";
  }
}

TEST(ResolveConflictsTest, RefusesAnOverflowingGradientAndBadGramMatrices) {
  Rng rng(21);
  Matrix g = Matrix::Ones(4, 2);
  g(1, 0) = std::numeric_limits<Scalar>::max() / 2;  // finite, but |g_0|^2 overflows
  absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.status().message().find("overflow"), std::string::npos) << s.status();
  EXPECT_EQ(ResolveConflictsInGramSpace(Matrix(2, 3), rng).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ResolveConflictsInGramSpace(Matrix(0, 0), rng).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ResolveConflictsTest, RejectsBadInput) {
  Rng rng(19);
  EXPECT_EQ(ResolveConflicts(Matrix(0, 3), rng).status().code(),
            absl::StatusCode::kInvalidArgument);
  Matrix g = Matrix::Ones(4, 2);
  g(2, 1) = std::nan("");
  EXPECT_EQ(ResolveConflicts(g, rng).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ResolveConflicts(Matrix::Ones(4, 2), rng, {.epsilon = -1.0}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// --- RewardStats -------------------------------------------------------------------------------

// T x K rewards whose objectives have very different scales and offsets (as r_EE vs r_QoS do).
Eigen::MatrixXd RewardBatch(Rng& rng, Eigen::Index t) {
  const double scale[5] = {1e3, 0.01, 1.0, 0.3, 50.0};
  const double offset[5] = {5e3, 0.5, -2.0, 0.7, -100.0};
  Eigen::MatrixXd r(t, 5);
  for (Eigen::Index i = 0; i < t; ++i) {
    for (int k = 0; k < 5; ++k) r(i, k) = offset[k] + scale[k] * rng.Normal();
  }
  return r;
}

void ExpectNearRelative(const Eigen::VectorXd& a, const Eigen::VectorXd& b, double tol) {
  ASSERT_EQ(a.size(), b.size());
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    EXPECT_NEAR(a(i), b(i), tol * std::max(std::abs(b(i)), double{1e-300})) << "entry " << i;
  }
}

TEST(RewardStatsTest, MergedEqualsOnePass) {
  Rng rng(21);
  const int sizes[] = {50, 1, 0, 200, 7, 64, 3, 120};
  std::vector<Eigen::MatrixXd> batches;
  Eigen::Index total = 0;
  for (int t : sizes) {
    batches.push_back(RewardBatch(rng, t));
    total += t;
  }
  Eigen::MatrixXd all(total, 5);
  Eigen::Index row = 0;
  for (const Eigen::MatrixXd& b : batches) {
    all.middleRows(row, b.rows()) = b;
    row += b.rows();
  }
  RewardStats one_pass(5);
  ASSERT_TRUE(one_pass.Update(all).ok());

  // Independent reference: two-pass mean and M2.
  const Eigen::VectorXd mean = all.colwise().mean().transpose();
  const Eigen::VectorXd m2 = (all.rowwise() - mean.transpose()).colwise().squaredNorm().transpose();
  EXPECT_EQ(one_pass.count(), total);
  ExpectNearRelative(one_pass.Mean(), mean, 1e-12);
  ExpectNearRelative(one_pass.M2(), m2, 1e-12);

  // (a) one client updating batch by batch; (b) one client per batch, merged as a tree.
  RewardStats sequential(5);
  std::vector<RewardStats> clients;
  for (const Eigen::MatrixXd& b : batches) {
    ASSERT_TRUE(sequential.Update(b).ok());
    RewardStats c(5);
    ASSERT_TRUE(c.Update(b).ok());
    clients.push_back(c);
  }
  while (clients.size() > 1) {
    std::vector<RewardStats> next;
    for (size_t i = 0; i + 1 < clients.size(); i += 2) {
      ASSERT_TRUE(clients[i].Merge(clients[i + 1]).ok());
      next.push_back(clients[i]);
    }
    if (clients.size() % 2 == 1) next.push_back(clients.back());
    clients = next;
  }
  for (const RewardStats* s : {&sequential, &clients.front()}) {
    EXPECT_EQ(s->count(), total);
    ExpectNearRelative(s->Mean(), one_pass.Mean(), 1e-12);
    ExpectNearRelative(s->M2(), one_pass.M2(), 1e-12);
    ExpectNearRelative(s->Std(), one_pass.Std(), 1e-12);
  }
}

TEST(RewardStatsTest, PopulationStdOfKnownData) {
  Eigen::MatrixXd r(4, 1);
  r << 1.0, 2.0, 3.0, 4.0;
  RewardStats s(1);
  ASSERT_TRUE(s.Update(r).ok());
  EXPECT_DOUBLE_EQ(s.Mean()(0), 2.5);
  EXPECT_DOUBLE_EQ(s.M2()(0), 5.0);
  EXPECT_DOUBLE_EQ(s.Std()(0), std::sqrt(1.25));  // population: sqrt(M2 / n)
}

TEST(RewardStatsTest, NormalizeGivesZeroMeanUnitStd) {
  Rng rng(22);
  const Eigen::MatrixXd r = RewardBatch(rng, 500);
  RewardStats s(5);
  ASSERT_TRUE(s.Update(r.topRows(200)).ok());
  ASSERT_TRUE(s.Update(r.bottomRows(300)).ok());
  absl::StatusOr<Eigen::MatrixXd> z = s.Normalize(r);
  ASSERT_TRUE(z.ok()) << z.status();
  for (int k = 0; k < 5; ++k) {
    const double mean = z->col(k).mean();
    const double std = std::sqrt((z->col(k).array() - mean).square().mean());
    EXPECT_NEAR(mean, 0.0, 1e-10) << "objective " << k;
    EXPECT_NEAR(std, 1.0, 1e-6) << "objective " << k;  // nu / (nu + eps), nu >= 0.01
  }
  // eq. 17 entry by entry.
  EXPECT_DOUBLE_EQ((*z)(7, 3), (r(7, 3) - s.Mean()(3)) / (s.Std()(3) + kGdpoEpsilon));
}

TEST(RewardStatsTest, RejectsBadInput) {
  RewardStats s(5);
  EXPECT_EQ(s.Normalize(Eigen::MatrixXd::Zero(3, 5)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(s.Update(Eigen::MatrixXd::Zero(3, 4)).code(), absl::StatusCode::kInvalidArgument);
  Eigen::MatrixXd bad = Eigen::MatrixXd::Zero(3, 5);
  bad(1, 1) = std::numeric_limits<double>::infinity();
  EXPECT_EQ(s.Update(bad).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.count(), 0);
  EXPECT_EQ(s.Merge(RewardStats(4)).code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(s.Update(Eigen::MatrixXd::Ones(2, 5)).ok());
  EXPECT_EQ(s.Normalize(Eigen::MatrixXd::Zero(3, 4)).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(RewardStats::FromMoments(3, Eigen::VectorXd::Zero(2), -Eigen::VectorXd::Ones(2)).ok());
  EXPECT_FALSE(RewardStats::FromMoments(0, Eigen::VectorXd::Ones(2), Eigen::VectorXd::Zero(2)).ok());
}

TEST(RewardStatsTest, RoundTripsBitExactly) {
  Rng rng(23);
  RewardStats s(5);
  ASSERT_TRUE(s.Update(RewardBatch(rng, 333)).ok());
  std::string bytes;
  s.AppendTo(&bytes);
  bytes += "trailing";
  std::string_view in = bytes;
  absl::StatusOr<RewardStats> back = RewardStats::Parse(&in);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(in, "trailing");
  EXPECT_EQ(back->count(), s.count());
  EXPECT_TRUE(BitEqual(back->Mean(), s.Mean()));
  EXPECT_TRUE(BitEqual(back->M2(), s.M2()));
  std::string again;
  back->AppendTo(&again);
  EXPECT_EQ(again + "trailing", bytes);

  std::string_view truncated(bytes.data(), bytes.size() / 2);
  EXPECT_EQ(RewardStats::Parse(&truncated).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::align
