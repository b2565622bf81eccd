// One agent's on-policy experience since the last update: (o_t, a_t, log pi_old(a_t | o_t),
// r^raw_t in R^K, done_t) per step (paper Algorithm 1, "store transition locally"). Raw rewards are
// kept unnormalised; the GDPO z-score (eq. 17) is applied by Stage 1 with the global statistics.
#ifndef SCFL_CORE_RL_ROLLOUT_BUFFER_H_
#define SCFL_CORE_RL_ROLLOUT_BUFFER_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/random.h"
#include "core/nn/types.h"
#include "core/rl/ppo.h"

namespace scfl::rl {

inline constexpr int kNumObjectives = 5;  // K: EE, Fair, Load, Cov, QoS (paper eq. 16)

class RolloutBuffer {
 public:
  // An empty buffer for observations of obs_dim features and K = num_objectives reward components.
  // REQUIRES: obs_dim > 0, num_objectives > 0.
  explicit RolloutBuffer(int obs_dim, int num_objectives = kNumObjectives);

  // Appends one step. Returns InvalidArgument (and stores nothing) when obs.size() != obs_dim(),
  // reward.size() != num_objectives(), action < 0, or any value is NaN/Inf.
  absl::Status Add(const Eigen::Ref<const nn::Vector>& obs, int action, nn::Scalar log_prob,
                   const Eigen::Ref<const nn::Vector>& reward, bool done);
  // Removes every step (keeps the capacity).
  void Clear();

  int size() const { return static_cast<int>(actions_.size()); }
  bool empty() const { return actions_.empty(); }
  int obs_dim() const { return obs_dim_; }
  int num_objectives() const { return num_objectives_; }

  // Returns the observations, obs_dim x T (step t in column t).
  nn::Matrix Observations() const;
  // Returns the actions a_t.
  const std::vector<int>& actions() const { return actions_; }
  // Returns log pi_old(a_t | o_t), T.
  nn::Vector LogProbs() const;
  // Returns the raw reward vectors, T x K (step t in row t: the layout VectorGae takes).
  nn::Matrix Rewards() const;
  // Returns the done flags (done_t: the episode ended at step t).
  const std::vector<bool>& dones() const { return dones_; }

  // Returns the samples `indices` (in that order) as a PPO minibatch whose advantage rows are taken
  // from `advantages` (T x K', any K' >= 1, e.g. the GAE of these steps or a scalarised column).
  // Returns InvalidArgument when an index is outside [0, size()), indices is empty, or
  // advantages.rows() != size().
  absl::StatusOr<PpoMinibatch> Minibatch(const std::vector<int>& indices,
                                         const nn::Matrix& advantages) const;
  // The same into *out, reusing its buffers (no allocation once they have the batch's sizes).
  // On an error *out is unspecified.
  absl::Status Minibatch(const std::vector<int>& indices, const nn::Matrix& advantages,
                         PpoMinibatch* out) const;

 private:
  int obs_dim_;
  int num_objectives_;
  std::vector<nn::Scalar> obs_;      // T * obs_dim, step-major
  std::vector<int> actions_;
  std::vector<nn::Scalar> log_probs_;
  std::vector<nn::Scalar> rewards_;  // T * K, step-major
  std::vector<bool> dones_;
};

// Returns a fresh seeded permutation of 0..n-1 cut into consecutive minibatches of minibatch_size;
// the last one holds the n % minibatch_size remainder when it is non-zero, so every sample is used
// exactly once per epoch. n == 0 gives no minibatches. REQUIRES: n >= 0, minibatch_size > 0.
std::vector<std::vector<int>> MinibatchIndices(int n, int minibatch_size, Rng& rng);
// The same into *batches with *perm as scratch, reusing their storage (no allocation once they
// have the sizes): the same draws and the same minibatches.
void MinibatchIndices(int n, int minibatch_size, Rng& rng, std::vector<int>* perm,
                      std::vector<std::vector<int>>* batches);

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_ROLLOUT_BUFFER_H_
