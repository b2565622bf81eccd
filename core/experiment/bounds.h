// Finite but huge numbers pass a finiteness check and then overflow (a reward-statistics mean of
// 1e308 gives Inf in the merged statistics; an actor of 1e308 weights gives NaN log-probabilities).
// The values that cross a trust boundary (a learner's upload, a broadcast actor, the statistics a
// client sends) are therefore bounded too (docs/reliability.md, "Bounds"):
//   kMaxMagnitude       every reward, statistic mean, advantage, state entry and gradient entry:
//                       1e15, so that squares and sums over 10^9 samples stay far below DBL_MAX
//                       (1e15^2 x 1e9 = 1e39), while the platform's own values are O(1e3) at most;
//   kMaxActorParameter  every actor parameter: 1e6 (trained weights are O(1)); with it every logit
//                       is below (width + 1) 1e6 and log-softmax stays finite.
#ifndef SCFL_CORE_EXPERIMENT_BOUNDS_H_
#define SCFL_CORE_EXPERIMENT_BOUNDS_H_

#include <cmath>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"
#include "core/nn/fast_math.h"
#include "core/nn/types.h"

namespace scfl::experiment {

inline constexpr double kMaxMagnitude = 1e15;
inline constexpr double kMaxActorParameter = 1e6;

// OK, or InvalidArgument "FIELD: entry I is X, |X| above BOUND" for the first entry of `m` (a
// vector or matrix) above `bound` in magnitude (NaN included).
template <class M>
absl::Status CheckBounded(const M& m, double bound, const std::string& field) {
  if (nn::MaxAbs(m) <= bound) return absl::OkStatus();  // the common case: one vectorised pass
  const auto* data = m.data();
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    const double v = static_cast<double>(data[i]);
    if (!(std::abs(v) <= bound)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s: entry %d is %g, |value| above the bound %g", field, i, v, bound));
    }
  }
  return absl::OkStatus();
}

// The one-pass check of a value crossing a trust boundary: OK when every entry is finite and
// |x| <= bound; else InvalidArgument `not_finite()` when an entry is NaN/Inf, or CheckBounded's
// message naming `field()`. One vectorised pass in the common case, and the messages are only
// built on failure (ApplyRound runs it on every upload of every round).
template <class M, class NotFinite, class Field>
absl::Status CheckFiniteAndBounded(const M& m, double bound, NotFinite not_finite, Field field) {
  const double max_abs = nn::MaxAbs(m);
  if (max_abs <= bound) return absl::OkStatus();
  if (!std::isfinite(max_abs)) return absl::InvalidArgumentError(not_finite());
  return CheckBounded(m, bound, field());
}

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_BOUNDS_H_
