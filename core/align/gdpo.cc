#include "core/align/gdpo.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "absl/strings/str_format.h"
#include "core/nn/serialize.h"

namespace scfl::align {
namespace {

constexpr std::string_view kRewardStatsTag = "scfl.align.RewardStats.v1";          // int64 count
constexpr std::string_view kWeightedRewardStatsTag = "scfl.align.RewardStats.v2";  // double count

}  // namespace

RewardStats::RewardStats(int num_objectives)
    : mean_(Vector::Zero(std::max(0, num_objectives))),
      m2_(Vector::Zero(std::max(0, num_objectives))) {}

absl::StatusOr<RewardStats> RewardStats::FromMoments(Scalar count, const Vector& mean,
                                                     const Vector& m2) {
  if (!(count >= 0) || !std::isfinite(count)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats: count = %g, must be finite and >= 0", count));
  }
  if (mean.size() == 0 || mean.size() != m2.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats: mean has %d entries and m2 %d; need the same K >= 1",
                        mean.size(), m2.size()));
  }
  if (!mean.allFinite() || !m2.allFinite()) {
    return absl::InvalidArgumentError("RewardStats: mean or m2 has a NaN or Inf entry");
  }
  if ((m2.array() < 0.0).any()) {
    return absl::InvalidArgumentError("RewardStats: m2 has a negative entry");
  }
  if (count == 0 && (!mean.isZero(0.0) || !m2.isZero(0.0))) {
    return absl::InvalidArgumentError("RewardStats: count = 0 but mean or m2 is non-zero");
  }
  RewardStats stats(static_cast<int>(mean.size()));
  stats.count_ = count;
  stats.mean_ = mean;
  stats.m2_ = m2;
  return stats;
}

Vector RewardStats::Std() const {
  if (count_ <= 1) return Vector::Zero(mean_.size());
  return (m2_ / count_).cwiseSqrt();  // population std, nu_k
}

absl::Status RewardStats::Update(const Matrix& batch) {
  if (batch.cols() != mean_.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RewardStats::Update: batch has %d columns, expected K = %d (one row per step)",
        batch.cols(), mean_.size()));
  }
  if (batch.rows() == 0) return absl::OkStatus();
  if (!batch.allFinite()) {
    return absl::InvalidArgumentError("RewardStats::Update: batch has a NaN or Inf entry");
  }
  RewardStats b(num_objectives());
  b.count_ = static_cast<Scalar>(batch.rows());
  b.mean_ = batch.colwise().mean().transpose();
  b.m2_ = (batch.rowwise() - b.mean_.transpose()).colwise().squaredNorm().transpose();
  return Merge(b);
}

absl::Status RewardStats::Merge(const RewardStats& other) {
  if (other.mean_.size() != mean_.size()) {
    return absl::InvalidArgumentError(absl::StrFormat("RewardStats::Merge: %d objectives into %d",
                                                      other.mean_.size(), mean_.size()));
  }
  if (other.count_ == 0) return absl::OkStatus();
  if (count_ == 0) {
    *this = other;
    return absl::OkStatus();
  }
  const Scalar na = count_;
  const Scalar nb = other.count_;
  const Scalar n = na + nb;
  const Vector delta = other.mean_ - mean_;
  mean_ += delta * (nb / n);
  m2_ += other.m2_ + delta.cwiseAbs2() * (na * nb / n);
  count_ += other.count_;
  return absl::OkStatus();
}

absl::Status RewardStats::Decay(Scalar beta) {
  if (!(beta > 0 && beta <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats::Decay: beta = %g, must be in (0, 1]", beta));
  }
  if (beta == 1) return absl::OkStatus();
  count_ *= beta;
  m2_ *= beta;
  return absl::OkStatus();
}

absl::StatusOr<Matrix> RewardStats::Normalize(const Matrix& raw) const {
  if (raw.cols() != mean_.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats::Normalize: rewards have %d columns, expected K = %d",
                        raw.cols(), mean_.size()));
  }
  if (count_ == 0) {
    return absl::FailedPreconditionError("RewardStats::Normalize: no statistics yet (count = 0)");
  }
  const Eigen::Array<Scalar, 1, Eigen::Dynamic> inv =
      (Std().array() + kGdpoEpsilon).inverse().transpose();
  // eq. 17: (r - mu_k) / (nu_k + eps)
  return ((raw.rowwise() - mean_.transpose()).array().rowwise() * inv).matrix();
}

void RewardStats::AppendTo(std::string* out) const {
  if (whole_count()) {  // the v1 record, byte for byte as before fractional counts existed
    nn::AppendString(out, kRewardStatsTag);
    nn::AppendInt(out, static_cast<int64_t>(count_));
  } else {
    nn::AppendString(out, kWeightedRewardStatsTag);
    nn::AppendScalar(out, count_);
  }
  nn::AppendVector(out, mean_);
  nn::AppendVector(out, m2_);
}

absl::StatusOr<RewardStats> RewardStats::Parse(std::string_view* in) {
  absl::StatusOr<std::string> tag = nn::ReadString(in);
  if (!tag.ok()) return tag.status();
  Scalar count = 0;
  if (*tag == kRewardStatsTag) {
    absl::StatusOr<int64_t> c = nn::ReadInt(in);
    if (!c.ok()) return c.status();
    if (*c < 0) {
      return absl::InvalidArgumentError(absl::StrFormat("RewardStats::Parse: count = %d < 0", *c));
    }
    count = static_cast<Scalar>(*c);
  } else if (*tag == kWeightedRewardStatsTag) {
    absl::StatusOr<Scalar> c = nn::ReadScalar(in);
    if (!c.ok()) return c.status();
    count = *c;
  } else {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RewardStats::Parse: record tag \"%s\", expected \"%s\" or \"%s\"", *tag,
        kRewardStatsTag, kWeightedRewardStatsTag));
  }
  absl::StatusOr<Vector> mean = nn::ReadVector(in);
  if (!mean.ok()) return mean.status();
  absl::StatusOr<Vector> m2 = nn::ReadVector(in);
  if (!m2.ok()) return m2.status();
  return FromMoments(count, *mean, *m2);
}

absl::StatusOr<ConflictSummary> ResolveConflicts(const Matrix& g, Rng& rng,
                                                 const ConflictOptions& options) {
  if (g.rows() == 0 || g.cols() == 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ResolveConflicts: gradient matrix is %d x %d, need P x K >= 1 x 1", g.rows(), g.cols()));
  }
  if (!g.allFinite()) {
    return absl::InvalidArgumentError("ResolveConflicts: a gradient has a NaN or Inf entry");
  }
  if (!(options.epsilon >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("ResolveConflicts: epsilon = %g, must be >= 0", options.epsilon));
  }
  const int k_count = static_cast<int>(g.cols());

  ConflictSummary s;
  // Pairwise diagnostics of the original gradients, from their Gram matrix (K(K+1)/2 dot products:
  // for a P x K matrix this is several times faster than Eigen's blocked g^T g).
  Matrix gram(k_count, k_count);
  for (int k = 0; k < k_count; ++k) {
    for (int j = k; j < k_count; ++j) gram(k, j) = gram(j, k) = g.col(k).dot(g.col(j));
  }
  s.cosine_before = Matrix::Zero(k_count, k_count);
  for (int k = 0; k < k_count; ++k) {
    for (int j = 0; j < k_count; ++j) {
      const Scalar denom = std::sqrt(gram(k, k) * gram(j, j));
      if (denom > 0.0) s.cosine_before(k, j) = std::clamp(gram(k, j) / denom, -1.0, 1.0);
      if (k < j && gram(k, j) < 0.0) ++s.num_conflicting_pairs;
    }
  }

  s.projected = g;
  s.last_projected_on.assign(k_count, -1);
  if (options.resolve_conflicts) {
    s.order.resize(k_count);
    std::iota(s.order.begin(), s.order.end(), 0);
    for (int n = k_count - 1; n > 0; --n) {  // Fisher-Yates, fresh at every call
      std::swap(s.order[n], s.order[rng.UniformInt(static_cast<uint64_t>(n) + 1)]);
    }
    for (int k = 0; k < k_count; ++k) {
      auto g_k = s.projected.col(k);
      for (int j : s.order) {
        if (j == k) continue;
        const Scalar dot = g_k.dot(g.col(j));
        if (dot < 0.0) {
          g_k -= (dot / (gram(j, j) + options.epsilon)) * g.col(j);  // eq. 18
          s.last_projected_on[k] = j;
          ++s.num_projections;
        }
      }
    }
  }
  s.g = s.projected.col(0);
  for (int k = 1; k < k_count; ++k) s.g += s.projected.col(k);  // g_i = sum_k g_{i,k}
  return s;
}

}  // namespace scfl::align
