#include "core/baselines/kmeans.h"

#include <algorithm>
#include <numeric>
#include <vector>

#include "gtest/gtest.h"
#include "tests/unit/baselines/blobs.h"

namespace scfl::baselines {
namespace {

using Matrix = Eigen::MatrixXd;
using Scalar = double;

using testing::GaussianBlobs;

Matrix UniformPoints(int n, Rng& rng) {
  Matrix points(2, n);
  for (int p = 0; p < n; ++p) {
    points(0, p) = rng.Uniform(0.0, 2000.0);
    points(1, p) = rng.Uniform(0.0, 2000.0);
  }
  return points;
}

// Four blobs away from any symmetric layout, so a broken solver cannot land on them by luck.
Matrix FourCentres() {
  Matrix centres(2, 4);
  centres << 250.0, 1600.0, 700.0, 1800.0,  //
      400.0, 300.0, 1700.0, 1450.0;
  return centres;
}

TEST(KMeansTest, RecoversWellSeparatedBlobsBijectively) {
  const Matrix centres = FourCentres();
  constexpr int kPerBlob = 500;  // sample-mean error sd 20 / sqrt(500) = 0.9 m per axis
  for (uint64_t seed = 1; seed <= 10; ++seed) {
    Rng data_rng = Rng::Stream(seed, "blobs");
    const Matrix points = GaussianBlobs(centres, kPerBlob, 20.0, data_rng);
    Rng rng = Rng::Stream(seed, "kmeans");
    absl::StatusOr<KMeansSummary> result = KMeans(points, 4, rng);
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_TRUE(result->converged);
    std::vector<int> match(4, -1);  // match[true centre] = recovered centroid
    for (int c = 0; c < 4; ++c) {
      for (int j = 0; j < 4; ++j) {
        if ((result->centroids.col(j) - centres.col(c)).norm() < 5.0) {
          EXPECT_EQ(match[c], -1) << "two centroids near centre " << c;
          match[c] = j;
        }
      }
      ASSERT_GE(match[c], 0) << "seed " << seed << ": no centroid within 5 m of centre " << c;
    }
    std::vector<int> sorted = match;
    std::sort(sorted.begin(), sorted.end());
    EXPECT_EQ(sorted, (std::vector<int>{0, 1, 2, 3})) << "not a bijection, seed " << seed;
    // Each blob is exactly one cluster, whose centroid is the blob's sample mean.
    for (int c = 0; c < 4; ++c) {
      for (int p = 0; p < kPerBlob; ++p) {
        EXPECT_EQ(result->assignment[c * kPerBlob + p], match[c]);
      }
      const Eigen::VectorXd mean = points.middleCols(c * kPerBlob, kPerBlob).rowwise().mean();
      EXPECT_NEAR((result->centroids.col(match[c]) - mean).norm(), 0.0, 1e-9);
    }
  }
}

TEST(KMeansTest, SeedingIsDeterministicForASeedAndDiffersForAnother) {
  Rng data_rng(7);
  const Matrix points = UniformPoints(500, data_rng);
  Rng a(42), b(42), c(43);
  const Matrix seeds_a = KMeansPlusPlusSeeds(points, 6, a);
  const Matrix seeds_b = KMeansPlusPlusSeeds(points, 6, b);
  const Matrix seeds_c = KMeansPlusPlusSeeds(points, 6, c);
  EXPECT_EQ(seeds_a, seeds_b);
  EXPECT_NE(seeds_a, seeds_c);

  Rng d(42), e(42), f(43);
  absl::StatusOr<KMeansSummary> rd = KMeans(points, 6, d);
  absl::StatusOr<KMeansSummary> re = KMeans(points, 6, e);
  absl::StatusOr<KMeansSummary> rf = KMeans(points, 6, f);
  ASSERT_TRUE(rd.ok() && re.ok() && rf.ok());
  EXPECT_EQ(rd->centroids, re->centroids);
  EXPECT_EQ(rd->assignment, re->assignment);
  EXPECT_EQ(rd->inertia, re->inertia);
  EXPECT_NE(rd->inertia_history.front(), rf->inertia_history.front());
}

TEST(KMeansTest, SeedsAreDistinctDataPoints) {
  Rng data_rng(3);
  const Matrix points = UniformPoints(200, data_rng);
  Rng rng(5);
  const Matrix seeds = KMeansPlusPlusSeeds(points, 10, rng);
  for (int j = 0; j < 10; ++j) {
    bool found = false;
    for (int p = 0; p < 200; ++p) found = found || seeds.col(j) == points.col(p);
    EXPECT_TRUE(found) << "seed " << j << " is not a data point";
    for (int i = 0; i < j; ++i) EXPECT_NE(seeds.col(i), seeds.col(j));
  }
}

// D^2 sampling: with one far-away point and a tight clump, the second seed is the far point almost
// surely whenever the first seed is in the clump.
TEST(KMeansTest, PlusPlusPrefersFarPoints) {
  Matrix points(2, 101);
  Rng data_rng(11);
  for (int p = 0; p < 100; ++p) {
    points(0, p) = data_rng.Normal(0.0, 1.0);
    points(1, p) = data_rng.Normal(0.0, 1.0);
  }
  points(0, 100) = 1000.0;
  points(1, 100) = 1000.0;
  int far_chosen = 0;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    Rng rng(seed);
    const Matrix seeds = KMeansPlusPlusSeeds(points, 2, rng);
    far_chosen += (seeds.col(0)(0) == 1000.0 || seeds.col(1)(0) == 1000.0);
  }
  EXPECT_EQ(far_chosen, 200);
}

TEST(KMeansTest, InertiaNeverIncreasesAcrossLloydIterations) {
  for (uint64_t seed = 0; seed < 5; ++seed) {
    Rng data_rng = Rng::Stream(seed, "uniform");
    const Matrix points = UniformPoints(1000, data_rng);
    Rng rng = Rng::Stream(seed, "kmeans");
    absl::StatusOr<KMeansSummary> result = KMeans(points, 12, rng, {.max_iter = 500});
    ASSERT_TRUE(result.ok());
    ASSERT_TRUE(result->converged);
    ASSERT_GE(result->inertia_history.size(), 3u) << "too easy to test monotonicity";
    for (size_t t = 1; t < result->inertia_history.size(); ++t) {
      EXPECT_LE(result->inertia_history[t], result->inertia_history[t - 1] * (1.0 + 1e-12))
          << "seed " << seed << " iteration " << t;
    }
    // A strict decrease overall: the Lloyd steps did something.
    EXPECT_LT(result->inertia_history.back(), result->inertia_history.front());
    // The fixed point: each point is with its nearest centroid, centroids are cluster means, and the
    // reported inertia is the recomputed one.
    Scalar inertia = 0.0;
    Matrix sums = Matrix::Zero(2, 12);
    std::vector<int> count(12, 0);
    for (int p = 0; p < 1000; ++p) {
      const int a = result->assignment[p];
      const Scalar d = (points.col(p) - result->centroids.col(a)).squaredNorm();
      for (int j = 0; j < 12; ++j) {
        EXPECT_LE(d, (points.col(p) - result->centroids.col(j)).squaredNorm());
      }
      inertia += d;
      sums.col(a) += points.col(p);
      ++count[a];
    }
    EXPECT_NEAR(result->inertia, inertia, 1e-9 * inertia);
    for (int j = 0; j < 12; ++j) {
      ASSERT_GT(count[j], 0);
      EXPECT_NEAR((sums.col(j) / count[j] - result->centroids.col(j)).norm(), 0.0, 1e-9);
    }
  }
}

TEST(KMeansTest, MaxIterStopsEarlyWithoutConvergence) {
  Rng data_rng(9);
  const Matrix points = UniformPoints(2000, data_rng);
  Rng rng(1);
  absl::StatusOr<KMeansSummary> result = KMeans(points, 20, rng, {.max_iter = 1});
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->iterations, 1);
  EXPECT_FALSE(result->converged);
  EXPECT_EQ(result->inertia_history.size(), 2u);
}

// Duplicate points make k-means++ pick a duplicate seed, which leaves a cluster empty; the repair must
// give every cluster a point.
TEST(KMeansTest, EmptyClustersAreReseeded) {
  Matrix points(2, 4);
  points << 0.0, 0.0, 0.0, 10.0,  //
      0.0, 0.0, 0.0, 0.0;
  for (uint64_t seed = 0; seed < 20; ++seed) {
    Rng rng(seed);
    absl::StatusOr<KMeansSummary> result = KMeans(points, 3, rng);
    ASSERT_TRUE(result.ok());
    std::vector<int> count(3, 0);
    for (int a : result->assignment) ++count[a];
    for (int j = 0; j < 3; ++j) EXPECT_GT(count[j], 0) << "seed " << seed << " cluster " << j;
    EXPECT_EQ(result->inertia, 0.0);
  }
}

TEST(KMeansTest, RejectsBadArguments) {
  Rng rng(0);
  Matrix points = Matrix::Zero(2, 3);
  EXPECT_FALSE(KMeans(points, 4, rng).ok());
  EXPECT_FALSE(KMeans(points, 0, rng).ok());
  EXPECT_FALSE(KMeans(Matrix::Zero(3, 5), 2, rng).ok());
  EXPECT_FALSE(KMeans(points, 2, rng, {.max_iter = 0}).ok());
  points(1, 1) = std::numeric_limits<Scalar>::quiet_NaN();
  EXPECT_EQ(KMeans(points, 2, rng).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::baselines
