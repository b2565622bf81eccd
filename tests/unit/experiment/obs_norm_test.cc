// ObsNormalizer (core/experiment/obs_norm.h): the identity with empty statistics; with statistics
// x' = clip((x - mu) / sqrt(popvar + 1e-8), -clip, clip) against hand values (a feature of zero
// variance included); the matrix and vector Apply agree bit for bit; statistics of another size
// are refused and change nothing; the optional-statistics records round-trip (0 and K features)
// and refuse garbage and truncation.
#include "core/experiment/obs_norm.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <string_view>

#include "core/align/gdpo.h"
#include "core/common/random.h"
#include "core/nn/serialize.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/unit/tolerance.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

// A normalised value is (x - mu) * rsqrt(var + eps) in the networks' scalar: a few eps relative.
constexpr double kTol = testing::Tol(1e-12, 1e-6);

// Four observations of three features (one per row):
//   feature 0: 1, 2, 3, 6    mean 3, population variance (4 + 1 + 0 + 9) / 4 = 3.5
//   feature 1: 5, 5, 5, 5    mean 5, variance 0 (the scale is 1 / sqrt(1e-8) = 1e4)
//   feature 2: -2, 0, 2, 4   mean 1, variance (9 + 1 + 1 + 9) / 4 = 5
align::RewardStats KnownStats() {
  Eigen::MatrixXd rows(4, 3);
  rows << 1, 5, -2,  //
      2, 5, 0,       //
      3, 5, 2,       //
      6, 5, 4;
  align::RewardStats s(3);
  EXPECT_TRUE(s.Update(rows).ok());
  return s;
}

nn::Vector Vec(double a, double b, double c) {
  nn::Vector v(3);
  v << static_cast<nn::Scalar>(a), static_cast<nn::Scalar>(b), static_cast<nn::Scalar>(c);
  return v;
}

::testing::AssertionResult Near(double got, double want) {
  if (std::abs(got - want) <= kTol * std::max(1.0, std::abs(want))) {
    return ::testing::AssertionSuccess();
  }
  return ::testing::AssertionFailure() << got << " vs " << want;
}

TEST(ObsNormalizerTest, EmptyStatisticsAreTheIdentityEvenBeyondTheClip) {
  ObsNormalizer norm(3, 5.0);
  EXPECT_EQ(norm.dim(), 3);
  EXPECT_EQ(norm.clip(), 5.0);
  EXPECT_EQ(norm.stats().count(), 0.0);
  const nn::Vector x = Vec(100.0, -0.25, 7.5);
  nn::Vector out;
  norm.Apply(x, &out);
  EXPECT_TRUE(out == x);  // not clipped either
  nn::Matrix m(3, 2);
  m.col(0) = x;
  m.col(1) = -x;
  nn::Matrix mo;
  norm.Apply(m, &mo);
  EXPECT_TRUE(mo == m);
  // Setting empty statistics after real ones makes it the identity again.
  ASSERT_TRUE(norm.SetStats(KnownStats()).ok());
  norm.Apply(x, &out);
  EXPECT_FALSE(out == x);
  ASSERT_TRUE(norm.SetStats(align::RewardStats(3)).ok());
  norm.Apply(x, &out);
  EXPECT_TRUE(out == x);
  // A normaliser of 0 features (normalisation off) maps the empty observation to itself.
  ObsNormalizer none(0, 10.0);
  nn::Vector empty(0), e_out;
  none.Apply(empty, &e_out);
  EXPECT_EQ(e_out.size(), 0);
}

TEST(ObsNormalizerTest, NormalisesWithThePopulationVarianceAndClips) {
  ObsNormalizer norm(3, 5.0);
  ASSERT_TRUE(norm.SetStats(KnownStats()).ok());
  EXPECT_EQ(norm.stats().count(), 4.0);
  nn::Vector out;

  // Inside the clip: (x - mu) / sqrt(var + 1e-8) per feature.
  norm.Apply(Vec(4.0, 5.0, 0.0), &out);
  ASSERT_EQ(out.size(), 3);
  EXPECT_TRUE(Near(out[0], 1.0 / std::sqrt(3.5 + 1e-8)));
  EXPECT_EQ(out[1], 0.0);  // at the mean of a constant feature
  EXPECT_TRUE(Near(out[2], -1.0 / std::sqrt(5.0 + 1e-8)));
  // The sample variance (n - 1) would give 1 / sqrt(14 / 3): the population one is meant.
  EXPECT_GT(std::abs(out[0] - 1.0 / std::sqrt(14.0 / 3.0)), 0.05);

  // A zero-variance feature is scaled by 1 / sqrt(1e-8) = 1e4: 2^-12 above its mean gives
  // 2.44140625 (exact in float32 too), inside the clip.
  const double tiny = std::ldexp(1.0, -12);
  norm.Apply(Vec(1.0, 5.0 + tiny, 3.5), &out);
  EXPECT_TRUE(Near(out[0], -2.0 / std::sqrt(3.5 + 1e-8)));
  EXPECT_TRUE(Near(out[1], tiny * 1e4));
  EXPECT_TRUE(Near(out[2], 2.5 / std::sqrt(5.0 + 1e-8)));

  // Beyond +-clip: exactly +-clip (the constant feature's 1 above its mean is 1e4).
  norm.Apply(Vec(100.0, 4.0, -1000.0), &out);
  EXPECT_EQ(out[0], 5.0);
  EXPECT_EQ(out[1], -5.0);
  EXPECT_EQ(out[2], -5.0);
  norm.Apply(Vec(-100.0, 6.0, 1000.0), &out);
  EXPECT_EQ(out[0], -5.0);
  EXPECT_EQ(out[1], 5.0);
  EXPECT_EQ(out[2], 5.0);

  // Another clip, the same statistics.
  ObsNormalizer wide(3, 100.0);
  ASSERT_TRUE(wide.SetStats(KnownStats()).ok());
  wide.Apply(Vec(100.0, 5.0, 1.0), &out);
  EXPECT_TRUE(Near(out[0], 97.0 / std::sqrt(3.5 + 1e-8)));  // 51.85..., inside 100
  EXPECT_EQ(out[2], 0.0);
}

TEST(ObsNormalizerTest, MatrixAndVectorApplyAgreeBitForBit) {
  ObsNormalizer norm(3, 2.0);
  ASSERT_TRUE(norm.SetStats(KnownStats()).ok());
  Rng rng(7);
  nn::Matrix raw(3, 9);
  for (Eigen::Index j = 0; j < raw.size(); ++j) {
    raw.data()[j] = static_cast<nn::Scalar>(3.0 * rng.Normal() + 2.0);  // some beyond the clip
  }
  nn::Matrix m_out;
  norm.Apply(raw, &m_out);
  ASSERT_EQ(m_out.rows(), 3);
  ASSERT_EQ(m_out.cols(), 9);
  int clipped = 0;
  for (Eigen::Index c = 0; c < raw.cols(); ++c) {
    nn::Vector v_out;
    norm.Apply(nn::Vector(raw.col(c)), &v_out);
    EXPECT_TRUE(v_out == m_out.col(c)) << c;
    clipped += (m_out.col(c).array().abs() == 2.0).count();
  }
  EXPECT_GT(clipped, 0);  // the clip is part of the comparison
  EXPECT_LE(m_out.cwiseAbs().maxCoeff(), 2.0);
}

TEST(ObsNormalizerTest, StatisticsOfAnotherSizeAreRefusedAndChangeNothing) {
  ObsNormalizer norm(3, 5.0);
  ASSERT_TRUE(norm.SetStats(KnownStats()).ok());
  const nn::Vector x = Vec(4.0, 5.5, -1.0);
  nn::Vector before;
  norm.Apply(x, &before);

  align::RewardStats four(4);
  ASSERT_TRUE(four.Update(Eigen::MatrixXd::Constant(2, 4, 100.0)).ok());
  const absl::Status s = norm.SetStats(four);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("4 features"));
  EXPECT_THAT(s.message(), HasSubstr("has 3"));
  EXPECT_EQ(norm.SetStats(align::RewardStats(2)).code(), absl::StatusCode::kInvalidArgument);

  EXPECT_EQ(norm.stats().num_objectives(), 3);
  EXPECT_EQ(norm.stats().count(), 4.0);
  EXPECT_TRUE(norm.stats().Mean() == KnownStats().Mean());
  EXPECT_TRUE(norm.stats().M2() == KnownStats().M2());
  nn::Vector after;
  norm.Apply(x, &after);
  EXPECT_TRUE(after == before);

  // An identity normaliser stays the identity after a refused SetStats.
  ObsNormalizer id(3, 5.0);
  EXPECT_FALSE(id.SetStats(four).ok());
  id.Apply(x, &after);
  EXPECT_TRUE(after == x);
}

void ExpectSameStats(const align::RewardStats& a, const align::RewardStats& b) {
  ASSERT_EQ(a.num_objectives(), b.num_objectives());
  EXPECT_EQ(a.count(), b.count());
  EXPECT_TRUE(a.Mean() == b.Mean());
  EXPECT_TRUE(a.M2() == b.M2());
}

TEST(OptionalStatsTest, RoundTripsZeroAndKFeaturesBitExactly) {
  // 0 features (a choice that is off).
  std::string zero;
  AppendOptionalStats(align::RewardStats(0), &zero);
  std::string_view in = zero;
  absl::StatusOr<align::RewardStats> back = ParseOptionalStats(&in);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->num_objectives(), 0);
  EXPECT_EQ(back->count(), 0.0);
  EXPECT_TRUE(in.empty());

  // K features, with moments that are not round numbers, and empty ones of K features.
  Rng rng(11);
  Eigen::MatrixXd rows(13, 5);
  for (Eigen::Index j = 0; j < rows.size(); ++j) rows.data()[j] = rng.Normal() * 1e3 + 0.1;
  align::RewardStats k(5);
  ASSERT_TRUE(k.Update(rows).ok());
  align::RewardStats decayed = k;  // a fractional count (the v2 record)
  ASSERT_TRUE(decayed.Decay(0.3).ok());
  ASSERT_FALSE(decayed.whole_count());

  // Several records in a row: each parse consumes exactly its own.
  std::string all;
  AppendOptionalStats(k, &all);
  AppendOptionalStats(decayed, &all);
  AppendOptionalStats(align::RewardStats(5), &all);
  AppendOptionalStats(align::RewardStats(0), &all);
  in = all;
  absl::StatusOr<align::RewardStats> r1 = ParseOptionalStats(&in);
  absl::StatusOr<align::RewardStats> r2 = ParseOptionalStats(&in);
  absl::StatusOr<align::RewardStats> r3 = ParseOptionalStats(&in);
  absl::StatusOr<align::RewardStats> r4 = ParseOptionalStats(&in);
  ASSERT_TRUE(r1.ok() && r2.ok() && r3.ok() && r4.ok());
  ExpectSameStats(*r1, k);
  ExpectSameStats(*r2, decayed);
  ExpectSameStats(*r3, align::RewardStats(5));
  EXPECT_EQ(r4->num_objectives(), 0);
  EXPECT_TRUE(in.empty());
  // Writing what was read gives the same bytes.
  std::string again;
  for (const auto* r : {&r1, &r2, &r3, &r4}) AppendOptionalStats(**r, &again);
  EXPECT_EQ(again, all);
}

TEST(OptionalStatsTest, GarbageAndTruncationAreRefused) {
  align::RewardStats k(3);
  ASSERT_TRUE(k.Update(KnownStats().Mean().transpose()).ok());
  std::string full;
  AppendOptionalStats(k, &full);
  // Every proper prefix is a truncation.
  for (size_t n = 0; n < full.size(); ++n) {
    std::string_view in(full.data(), n);
    absl::StatusOr<align::RewardStats> r = ParseOptionalStats(&in);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << n;
  }
  auto parse = [](const std::string& bytes) {
    std::string_view in = bytes;
    return ParseOptionalStats(&in).status();
  };
  EXPECT_EQ(parse("nonsense").code(), absl::StatusCode::kInvalidArgument);
  // A negative or absurd feature count.
  std::string neg;
  nn::AppendInt(&neg, -1);
  EXPECT_THAT(parse(neg).message(), HasSubstr("-1 features"));
  std::string huge;
  nn::AppendInt(&huge, int64_t{1} << 21);
  k.AppendTo(&huge);
  EXPECT_THAT(parse(huge).message(), HasSubstr("features"));
  // A feature count that is not the record's.
  std::string mismatch;
  nn::AppendInt(&mismatch, 4);
  k.AppendTo(&mismatch);
  const absl::Status m = parse(mismatch);
  EXPECT_EQ(m.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(m.message(), HasSubstr("does not match"));
  // A feature count followed by garbage instead of a record.
  std::string bad_record;
  nn::AppendInt(&bad_record, 3);
  nn::AppendString(&bad_record, "scfl.align.NotStats.v1");
  EXPECT_EQ(parse(bad_record).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::experiment
