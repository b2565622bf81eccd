#include "core/align/ewc.h"

#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "tests/unit/align/test_vectors.h"
#include "tests/unit/nn/gradient_check.h"
#include "tests/unit/tolerance.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::RandomVector;
using testing::Vec2;

TEST(DiagonalFisherTest, MeanOfSquaredKnownGradients) {
  // Gradients (1, 2) and (3, -4): F = ((1 + 9) / 2, (4 + 16) / 2) = (5, 10).
  DiagonalFisher one_by_one(2);
  ASSERT_TRUE(one_by_one.AddSample(Vec2(1, 2)).ok());
  ASSERT_TRUE(one_by_one.AddSample(Vec2(3, -4)).ok());
  EXPECT_EQ(one_by_one.count(), 2);
  absl::StatusOr<Vector> f = one_by_one.Mean();
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(*f, Vec2(5, 10));

  Matrix batch(2, 2);
  // clang-format off
  batch << 1, 3,
           2, -4;
  // clang-format on
  DiagonalFisher batched(2);
  ASSERT_TRUE(batched.AddSamples(batch).ok());
  EXPECT_EQ(*batched.Mean(), Vec2(5, 10));

  DiagonalFisher a(2), b(2);
  ASSERT_TRUE(a.AddSample(Vec2(1, 2)).ok());
  ASSERT_TRUE(b.AddSample(Vec2(3, -4)).ok());
  ASSERT_TRUE(a.Merge(b).ok());
  EXPECT_EQ(*a.Mean(), Vec2(5, 10));
}

TEST(DiagonalFisherTest, RejectsBadInput) {
  DiagonalFisher f(3);
  EXPECT_EQ(f.Mean().status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(f.AddSample(Vec2(1, 1)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.AddSample(Vector::Constant(3, std::nan(""))).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.AddSamples(Matrix::Ones(2, 4)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.Merge(DiagonalFisher(4)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(f.count(), 0);
}

TEST(DiagonalFisherTest, FromSumsRebuildsAnAccumulatorBitExactly) {
  // A Fisher travels between processes as (sum_sq, count): the rebuilt accumulator has the same
  // sums, count and mean, and merges like the original.
  Rng rng(11);
  DiagonalFisher f(4);
  for (int b = 0; b < 3; ++b) ASSERT_TRUE(f.AddSample(RandomVector(rng, 4)).ok());
  const DiagonalFisher g = DiagonalFisher::FromSums(f.sum_sq(), f.count());
  EXPECT_EQ(g.count(), 3);
  EXPECT_EQ(g.num_params(), 4);
  EXPECT_TRUE(BitEqual(g.sum_sq(), f.sum_sq()));
  EXPECT_TRUE(BitEqual(*g.Mean(), *f.Mean()));

  DiagonalFisher merged_original(4), merged_rebuilt(4);
  ASSERT_TRUE(merged_original.Merge(f).ok());
  ASSERT_TRUE(merged_rebuilt.Merge(g).ok());
  ASSERT_TRUE(merged_rebuilt.Merge(DiagonalFisher::FromSums(Vector::Zero(4), 0)).ok());
  EXPECT_EQ(merged_rebuilt.count(), 3);
  EXPECT_TRUE(BitEqual(*merged_rebuilt.Mean(), *merged_original.Mean()));

  // Two samples (1, 2) and (3, -4): sums (10, 20), mean (5, 10).
  EXPECT_EQ(*DiagonalFisher::FromSums(Vec2(10, 20), 2).Mean(), Vec2(5, 10));
  EXPECT_EQ(DiagonalFisher::FromSums(Vec2(0, 0), 0).Mean().status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(EwcTest, PenaltyAndGradientOfAKnownCase) {
  // F = (1, 2), theta* = (0, 1), theta = (1, 3): sum F (theta - theta*)^2 = 1 + 8 = 9;
  // penalty = 10 / 2 * 9 = 45; gradient = 10 * (1 * 1, 2 * 2) = (10, 40).
  Ewc ewc;
  EXPECT_EQ(ewc.options().lambda, 10.0);
  ASSERT_TRUE(ewc.Consolidate("urban", Vec2(0, 1), Vec2(1, 2)).ok());
  EXPECT_DOUBLE_EQ(*ewc.Penalty(Vec2(1, 3)), 45.0);
  EXPECT_EQ(*ewc.Gradient(Vec2(1, 3)), Vec2(10, 40));
  EXPECT_DOUBLE_EQ(*ewc.Penalty(Vec2(0, 1)), 0.0);
}

TEST(EwcTest, GradientMatchesFiniteDifferences) {
  Rng rng(71);
  const Eigen::Index p = 60;
  Ewc ewc({.lambda = 3.5});
  for (const char* task : {"urban", "suburban"}) {
    ASSERT_TRUE(ewc.Consolidate(task, RandomVector(rng, p), RandomVector(rng, p).cwiseAbs()).ok());
  }
  const Vector theta = RandomVector(rng, p);
  absl::StatusOr<Vector> grad = ewc.Gradient(theta);
  ASSERT_TRUE(grad.ok()) << grad.status();
  const double h = scfl::testing::kFdStep;
  const double penalty = *ewc.Penalty(theta);
  // The penalty is quadratic, so a central difference has no truncation error: only rounding is
  // left. float32: the penalty (~3e2 here) is a float sum of 2 P = 120 terms, rounded to
  // ~4 eps |penalty| (eps = 6e-8), which the difference over 2 h turns into 4 eps |penalty| / h
  // = 2.3e-2 absolute; theta_i +- h rounds too, making the step off by eps |theta_i| / h relative.
  // The components are 0.07..30, so lambda instead of lambda / 2 or a lost task is off by far more.
  const Vector fd = nn::testing::FiniteDifference([&](const Vector& x) { return *ewc.Penalty(x); },
                                                  theta, h);
  for (Eigen::Index i = 0; i < p; ++i) {
    const double tol_float =
        4 * 6e-8 * penalty / h + 6e-8 * (std::abs(theta(i)) + h) / h * std::abs(fd(i));
    EXPECT_NEAR((*grad)(i), fd(i),
                scfl::testing::Tol(1e-6 * std::max<double>(1.0, std::abs(fd(i))), tol_float))
        << "parameter " << i;
  }
}

TEST(EwcTest, NoTasksMeansNoPenalty) {
  Ewc ewc;
  EXPECT_EQ(*ewc.Penalty(Vector::Ones(5)), 0.0);
  EXPECT_EQ(*ewc.Gradient(Vector::Ones(5)), Vector::Zero(5));
}

TEST(EwcTest, RejectsBadInput) {
  Ewc ewc;
  EXPECT_EQ(ewc.Consolidate("t", Vec2(0, 0), Vec2(1, -1)).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ewc.Consolidate("t", Vec2(0, 0), Vector::Ones(3)).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ewc.Consolidate("t", Vec2(std::nan(""), 0), Vec2(1, 1)).code(),
            absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(ewc.Consolidate("t", Vec2(0, 0), Vec2(1, 1)).ok());
  EXPECT_EQ(ewc.Consolidate("u", Vector::Ones(3), Vector::Ones(3)).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ewc.Penalty(Vector::Ones(3)).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ewc.Gradient(Vector::Ones(3)).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ewc.num_tasks(), 1);
}

TEST(EwcTest, RoundTripsBitExactly) {
  Rng rng(72);
  Ewc ewc({.lambda = 7.25});
  ASSERT_TRUE(
      ewc.Consolidate("urban", RandomVector(rng, 33), RandomVector(rng, 33).cwiseAbs2()).ok());
  ASSERT_TRUE(ewc.Consolidate("suburban", RandomVector(rng, 33), Vector::Zero(33)).ok());
  std::string bytes;
  ewc.AppendTo(&bytes);
  std::string_view in = bytes;
  absl::StatusOr<Ewc> back = Ewc::Parse(&in);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(in.empty());
  EXPECT_EQ(back->num_tasks(), 2);
  EXPECT_EQ(back->options().lambda, 7.25);
  std::string again;
  back->AppendTo(&again);
  EXPECT_EQ(again, bytes);
  const Vector theta = RandomVector(rng, 33);
  EXPECT_EQ(*back->Penalty(theta), *ewc.Penalty(theta));
  EXPECT_TRUE(BitEqual(*back->Gradient(theta), *ewc.Gradient(theta)));
  std::string_view truncated(bytes.data(), bytes.size() - 1);
  EXPECT_EQ(Ewc::Parse(&truncated).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::align
