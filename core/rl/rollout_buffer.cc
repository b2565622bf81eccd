#include "core/rl/rollout_buffer.h"

#include <cmath>
#include <numeric>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/nn/check.h"

namespace scfl::rl {

RolloutBuffer::RolloutBuffer(int obs_dim, int num_objectives)
    : obs_dim_(obs_dim), num_objectives_(num_objectives) {
  SCFL_NN_CHECK(obs_dim > 0 && num_objectives > 0, "RolloutBuffer: sizes must be positive");
}

absl::Status RolloutBuffer::Add(const Eigen::Ref<const nn::Vector>& obs, int action,
                                nn::Scalar log_prob, const Eigen::Ref<const nn::Vector>& reward,
                                bool done) {
  if (obs.size() != obs_dim_) {
    return absl::InvalidArgumentError(
        absl::StrFormat("RolloutBuffer::Add: obs has %d features, expected %d", obs.size(), obs_dim_));
  }
  if (reward.size() != num_objectives_) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RolloutBuffer::Add: reward has %d components, expected %d", reward.size(), num_objectives_));
  }
  if (action < 0) {
    return absl::InvalidArgumentError(absl::StrFormat("RolloutBuffer::Add: action %d < 0", action));
  }
  if (!obs.allFinite() || !reward.allFinite() || !std::isfinite(log_prob)) {
    return absl::InvalidArgumentError("RolloutBuffer::Add: obs, log_prob or reward is NaN/Inf");
  }
  obs_.insert(obs_.end(), obs.data(), obs.data() + obs_dim_);
  actions_.push_back(action);
  log_probs_.push_back(log_prob);
  rewards_.insert(rewards_.end(), reward.data(), reward.data() + num_objectives_);
  dones_.push_back(done);
  return absl::OkStatus();
}

void RolloutBuffer::Clear() {
  obs_.clear();
  actions_.clear();
  log_probs_.clear();
  rewards_.clear();
  dones_.clear();
}

nn::Matrix RolloutBuffer::Observations() const {
  return Eigen::Map<const nn::Matrix>(obs_.data(), obs_dim_, size());
}

nn::Vector RolloutBuffer::LogProbs() const {
  return Eigen::Map<const nn::Vector>(log_probs_.data(), size());
}

nn::Matrix RolloutBuffer::Rewards() const {
  // Stored step-major, i.e. a K x T column-major block; transpose to T x K.
  return Eigen::Map<const nn::Matrix>(rewards_.data(), num_objectives_, size()).transpose();
}

absl::StatusOr<PpoMinibatch> RolloutBuffer::Minibatch(const std::vector<int>& indices,
                                                      const nn::Matrix& advantages) const {
  PpoMinibatch mb;
  if (absl::Status s = Minibatch(indices, advantages, &mb); !s.ok()) return s;
  return mb;
}

absl::Status RolloutBuffer::Minibatch(const std::vector<int>& indices,
                                      const nn::Matrix& advantages, PpoMinibatch* out) const {
  if (indices.empty()) return absl::InvalidArgumentError("RolloutBuffer::Minibatch: no indices");
  if (advantages.rows() != size() || advantages.cols() == 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "RolloutBuffer::Minibatch: advantages has %d rows x %d cols for %d steps", advantages.rows(),
        advantages.cols(), size()));
  }
  const int b_count = static_cast<int>(indices.size());
  PpoMinibatch& mb = *out;
  mb.obs.resize(obs_dim_, b_count);
  mb.actions.resize(b_count);
  mb.old_log_probs.resize(b_count);
  mb.advantages.resize(b_count, advantages.cols());
  for (int b = 0; b < b_count; ++b) {
    const int t = indices[b];
    if (t < 0 || t >= size()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "RolloutBuffer::Minibatch: index %d outside [0, %d)", t, size()));
    }
    mb.obs.col(b) = Eigen::Map<const nn::Vector>(obs_.data() + static_cast<size_t>(t) * obs_dim_,
                                                 obs_dim_);
    mb.actions[b] = actions_[t];
    mb.old_log_probs(b) = log_probs_[t];
    mb.advantages.row(b) = advantages.row(t);
  }
  return absl::OkStatus();
}

std::vector<std::vector<int>> MinibatchIndices(int n, int minibatch_size, Rng& rng) {
  std::vector<int> perm;
  std::vector<std::vector<int>> batches;
  MinibatchIndices(n, minibatch_size, rng, &perm, &batches);
  return batches;
}

void MinibatchIndices(int n, int minibatch_size, Rng& rng, std::vector<int>* perm_out,
                      std::vector<std::vector<int>>* batches) {
  SCFL_NN_CHECK(n >= 0 && minibatch_size > 0, "MinibatchIndices: bad sizes");
  std::vector<int>& perm = *perm_out;
  perm.resize(n);
  std::iota(perm.begin(), perm.end(), 0);
  for (int i = n - 1; i > 0; --i) {  // Fisher-Yates with the project's unbiased UniformInt
    std::swap(perm[i], perm[rng.UniformInt(static_cast<uint64_t>(i) + 1)]);
  }
  batches->resize((n + minibatch_size - 1) / minibatch_size);
  for (int start = 0, j = 0; start < n; start += minibatch_size, ++j) {
    const int end = std::min(n, start + minibatch_size);
    (*batches)[j].assign(perm.begin() + start, perm.begin() + end);
  }
}

}  // namespace scfl::rl
