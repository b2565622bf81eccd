#include "core/rl/gae.h"

#include "absl/strings/str_format.h"

namespace scfl::rl {

absl::StatusOr<GaeResult> VectorGae(const nn::Matrix& rewards, const nn::Matrix& values,
                                    const std::vector<bool>& dones, const GaeOptions& options) {
  const Eigen::Index t_count = rewards.rows();
  const Eigen::Index k_count = rewards.cols();
  if (values.rows() != t_count + 1 || values.cols() != k_count) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "GAE: values is %dx%d, expected (T+1)xK = %dx%d", values.rows(), values.cols(),
        t_count + 1, k_count));
  }
  if (static_cast<Eigen::Index>(dones.size()) != t_count) {
    return absl::InvalidArgumentError(
        absl::StrFormat("GAE: %d done flags for %d steps", dones.size(), t_count));
  }
  if (!rewards.allFinite() || !values.allFinite()) {
    return absl::InvalidArgumentError("GAE: rewards or values contain NaN/Inf");
  }
  if (!(options.gamma >= 0 && options.gamma <= 1 && options.lambda >= 0 && options.lambda <= 1)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "GAE: gamma %g and lambda %g must lie in [0, 1]", options.gamma, options.lambda));
  }
  GaeResult result;
  result.advantages.resize(t_count, k_count);
  nn::Vector next_advantage = nn::Vector::Zero(k_count);
  for (Eigen::Index t = t_count - 1; t >= 0; --t) {
    const nn::Scalar not_done = dones[t] ? 0.0 : 1.0;
    const nn::Vector delta = rewards.row(t).transpose() +
                             options.gamma * not_done * values.row(t + 1).transpose() -
                             values.row(t).transpose();  // TD residual per objective
    next_advantage = delta + options.gamma * options.lambda * not_done * next_advantage;
    result.advantages.row(t) = next_advantage.transpose();
  }
  result.returns = result.advantages + values.topRows(t_count);
  return result;
}

}  // namespace scfl::rl
