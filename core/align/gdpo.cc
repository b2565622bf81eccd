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
    : mean_(Eigen::VectorXd::Zero(std::max(0, num_objectives))),
      m2_(Eigen::VectorXd::Zero(std::max(0, num_objectives))) {}

absl::StatusOr<RewardStats> RewardStats::FromMoments(double count, const Eigen::VectorXd& mean,
                                                     const Eigen::VectorXd& m2) {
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

Eigen::VectorXd RewardStats::Std() const {
  if (count_ <= 1) return Eigen::VectorXd::Zero(mean_.size());
  return (m2_ / count_).cwiseSqrt();  // population std, nu_k
}

absl::Status RewardStats::Update(const Eigen::MatrixXd& batch) {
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
  b.count_ = static_cast<double>(batch.rows());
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
  const double na = count_;
  const double nb = other.count_;
  const double n = na + nb;
  const Eigen::VectorXd delta = other.mean_ - mean_;
  mean_ += delta * (nb / n);
  m2_ += other.m2_ + delta.cwiseAbs2() * (na * nb / n);
  count_ += other.count_;
  return absl::OkStatus();
}

absl::Status RewardStats::Decay(double beta) {
  if (!(beta > 0 && beta <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats::Decay: beta = %g, must be in (0, 1]", beta));
  }
  if (beta == 1) return absl::OkStatus();
  count_ *= beta;
  m2_ *= beta;
  return absl::OkStatus();
}

absl::StatusOr<Eigen::MatrixXd> RewardStats::Normalize(const Eigen::MatrixXd& raw) const {
  if (raw.cols() != mean_.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RewardStats::Normalize: rewards have %d columns, expected K = %d",
                        raw.cols(), mean_.size()));
  }
  if (count_ == 0) {
    return absl::FailedPreconditionError("RewardStats::Normalize: no statistics yet (count = 0)");
  }
  const Eigen::Array<double, 1, Eigen::Dynamic> inv =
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
  nn::AppendDoubles(out, mean_);
  nn::AppendDoubles(out, m2_);
}

absl::StatusOr<RewardStats> RewardStats::Parse(std::string_view* in) {
  absl::StatusOr<std::string> tag = nn::ReadString(in);
  if (!tag.ok()) return tag.status();
  double count = 0;
  if (*tag == kRewardStatsTag) {
    absl::StatusOr<int64_t> c = nn::ReadInt(in);
    if (!c.ok()) return c.status();
    if (*c < 0) {
      return absl::InvalidArgumentError(absl::StrFormat("RewardStats::Parse: count = %d < 0", *c));
    }
    count = static_cast<double>(*c);
  } else if (*tag == kWeightedRewardStatsTag) {
    absl::StatusOr<double> c = nn::ReadScalar(in);
    if (!c.ok()) return c.status();
    count = *c;
  } else {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RewardStats::Parse: record tag \"%s\", expected \"%s\" or \"%s\"", *tag,
        kRewardStatsTag, kWeightedRewardStatsTag));
  }
  absl::StatusOr<Eigen::VectorXd> mean = nn::ReadDoubles(in);
  if (!mean.ok()) return mean.status();
  absl::StatusOr<Eigen::VectorXd> m2 = nn::ReadDoubles(in);
  if (!m2.ok()) return m2.status();
  return FromMoments(count, *mean, *m2);
}

absl::StatusOr<ConflictSummary> ResolveConflictsInGramSpace(const Matrix& gram, Rng& rng,
                                                            const ConflictOptions& options) {
  ConflictSummary s;
  if (absl::Status st = ResolveConflictsInGramSpace(gram, rng, options, &s); !st.ok()) return st;
  return s;
}

absl::Status ResolveConflictsInGramSpace(const Matrix& gram, Rng& rng,
                                         const ConflictOptions& options, ConflictSummary* out) {
  if (gram.rows() == 0 || gram.rows() != gram.cols()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ResolveConflicts: Gram matrix is %d x %d, need K x K with K >= 1", gram.rows(),
        gram.cols()));
  }
  if (!gram.allFinite()) {
    return absl::InvalidArgumentError(
        "ResolveConflicts: a gradient has a NaN or Inf entry, or its squared norm overflows");
  }
  if (!(options.epsilon >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("ResolveConflicts: epsilon = %g, must be >= 0", options.epsilon));
  }
  const int k_count = static_cast<int>(gram.rows());

  ConflictSummary& s = *out;
  s.num_conflicting_pairs = 0;
  s.num_projections = 0;
  s.order.clear();
  s.cosine_before.setZero(k_count, k_count);
  for (int k = 0; k < k_count; ++k) {
    for (int j = 0; j < k_count; ++j) {
      const Scalar denom = std::sqrt(gram(k, k) * gram(j, j));
      if (denom > 0) s.cosine_before(k, j) = std::clamp<Scalar>(gram(k, j) / denom, -1, 1);
      if (k < j && gram(k, j) < 0) ++s.num_conflicting_pairs;
    }
  }

  s.projection.setIdentity(k_count, k_count);
  s.last_projected_on.assign(k_count, -1);
  if (options.resolve_conflicts) {
    s.order.resize(k_count);
    std::iota(s.order.begin(), s.order.end(), 0);
    for (int n = k_count - 1; n > 0; --n) {  // Fisher-Yates, fresh at every call
      std::swap(s.order[n], s.order[rng.UniformInt(static_cast<uint64_t>(n) + 1)]);
    }
    for (int k = 0; k < k_count; ++k) {
      auto c_k = s.projection.col(k);  // the copy of g_k is g * c_k
      for (int j : s.order) {
        if (j == k) continue;
        const Scalar dot = c_k.dot(gram.col(j));  // (g c_k) . g_j
        if (dot < 0) {
          c_k(j) -= dot / (gram(j, j) + options.epsilon);  // eq. 18
          s.last_projected_on[k] = j;
          ++s.num_projections;
        }
      }
    }
  }
  s.coefficients = s.projection.rowwise().sum();  // g_i = sum_k g C e_k = g (C 1)
  return absl::OkStatus();
}

void CombineColumns(const Matrix& g, const Vector& c, Vector* out) {
  *out = c(0) * g.col(0);
  for (Eigen::Index k = 1; k < g.cols(); ++k) *out += c(k) * g.col(k);
}

absl::StatusOr<ConflictSummary> ResolveConflicts(const Matrix& g, Rng& rng,
                                                 const ConflictOptions& options) {
  if (g.rows() == 0 || g.cols() == 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ResolveConflicts: gradient matrix is %d x %d, need P x K >= 1 x 1", g.rows(), g.cols()));
  }
  const Eigen::Index k_count = g.cols();
  // K(K+1)/2 dot products: for a P x K matrix this is several times faster than Eigen's blocked
  // g^T g. A NaN/Inf entry of g makes its column's squared norm NaN/Inf, which the Gram-space
  // step refuses.
  Matrix gram(k_count, k_count);
  for (Eigen::Index k = 0; k < k_count; ++k) {
    for (Eigen::Index j = k; j < k_count; ++j) gram(k, j) = gram(j, k) = g.col(k).dot(g.col(j));
  }
  absl::StatusOr<ConflictSummary> s = ResolveConflictsInGramSpace(gram, rng, options);
  if (!s.ok()) return s.status();
  CombineColumns(g, s->coefficients, &s->g);
  return s;
}

}  // namespace scfl::align
