#include "core/experiment/obs_norm.h"

#include <cmath>

#include "absl/strings/str_format.h"
#include "core/nn/serialize.h"

namespace scfl::experiment {

ObsNormalizer::ObsNormalizer(int dim, double clip) : clip_(clip), stats_(dim) {}

absl::Status ObsNormalizer::SetStats(const align::RewardStats& stats) {
  if (stats.num_objectives() != dim()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "observation statistics of %d features, the observation has %d", stats.num_objectives(),
        dim()));
  }
  stats_ = stats;
  identity_ = stats_.count() == 0;
  if (!identity_) {
    const Eigen::VectorXd var = stats_.M2() / stats_.count();  // population variance
    mean_ = stats_.Mean().cast<nn::Scalar>();
    inv_std_ = (var.array() + kObsNormEpsilon).rsqrt().matrix().cast<nn::Scalar>();
  }
  return absl::OkStatus();
}

void ObsNormalizer::Apply(const Eigen::Ref<const nn::Matrix>& raw, nn::Matrix* out) const {
  if (identity_) {
    *out = raw;
    return;
  }
  const nn::Scalar c = static_cast<nn::Scalar>(clip_);
  *out = ((raw.colwise() - mean_).array().colwise() * inv_std_.array()).cwiseMax(-c).cwiseMin(c);
}

void ObsNormalizer::Apply(const Eigen::Ref<const nn::Vector>& raw, nn::Vector* out) const {
  if (identity_) {
    *out = raw;
    return;
  }
  const nn::Scalar c = static_cast<nn::Scalar>(clip_);
  *out = ((raw - mean_).array() * inv_std_.array()).cwiseMax(-c).cwiseMin(c).matrix();
}

void AppendOptionalStats(const align::RewardStats& stats, std::string* out) {
  nn::AppendInt(out, stats.num_objectives());
  if (stats.num_objectives() > 0) stats.AppendTo(out);
}

absl::StatusOr<align::RewardStats> ParseOptionalStats(std::string_view* in) {
  absl::StatusOr<int64_t> features = nn::ReadInt(in);
  if (!features.ok()) return features.status();
  if (*features < 0 || *features > (int64_t{1} << 20)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("statistics of %d features (must be in [0, 2^20])", *features));
  }
  if (*features == 0) return align::RewardStats(0);
  absl::StatusOr<align::RewardStats> stats = align::RewardStats::Parse(in);
  if (!stats.ok()) return stats.status();
  if (stats->num_objectives() != *features) {
    return absl::InvalidArgumentError("statistics whose size does not match their record");
  }
  return stats;
}

}  // namespace scfl::experiment
