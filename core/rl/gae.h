// Vector generalised advantage estimation (Schulman et al. 2016) with one advantage per objective:
// the multi-head critic V_phi gives K values per state, and each reward component k gets its own
// A_{i,k} (paper Section IV-C, Stage 1; SPEC section 8: gamma 0.99, lambda 0.95).
//   delta_tk = r_tk + gamma (1 - done_t) V_{t+1,k} - V_tk
//   A_tk     = delta_tk + gamma lambda (1 - done_t) A_{t+1,k}
//   R_tk     = A_tk + V_tk   (the critic's regression target)
#ifndef SCFL_CORE_RL_GAE_H_
#define SCFL_CORE_RL_GAE_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::rl {

struct GaeOptions {
  nn::Scalar gamma = 0.99;   // discount
  nn::Scalar lambda = 0.95;  // GAE trace decay
};

struct GaeResult {
  nn::Matrix advantages;  // T x K, A_tk
  nn::Matrix returns;     // T x K, A_tk + V_tk
};

// Returns the advantages and returns of a trajectory segment of T steps.
// rewards: T x K (reward of step t in row t); values: (T + 1) x K, row t = V(s_t) and row T the
// bootstrap value of the state after the last step; dones: T flags, done_t = the episode ended at
// step t, so s_{t+1} is terminal: it is not bootstrapped and the trace is cut there. (For a time
// limit at the end of the segment pass done = false and the value of the final state in row T.)
// Returns InvalidArgument on shape mismatches, non-finite inputs, or gamma/lambda outside [0, 1].
absl::StatusOr<GaeResult> VectorGae(const nn::Matrix& rewards, const nn::Matrix& values,
                                    const std::vector<bool>& dones, const GaeOptions& options = {});

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_GAE_H_
