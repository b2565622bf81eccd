// Annealing schedules of G-MAPPO (SPEC section 8): the clip range shrinks linearly to 0 over the
// run and the entropy weight decays geometrically per episode.
#ifndef SCFL_CORE_RL_SCHEDULES_H_
#define SCFL_CORE_RL_SCHEDULES_H_

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/nn/types.h"

namespace scfl::rl {

inline constexpr nn::Scalar kInitialClipEpsilon = 0.2;
inline constexpr nn::Scalar kInitialEntropyCoef = 0.05;
inline constexpr nn::Scalar kEntropyDecayPerEpisode = 0.99;

// Returns eps(progress) = initial * (1 - progress), progress = fraction of the run done, clamped
// to [0, 1] (so 0.2 at the start and 0 at the end).
inline nn::Scalar ClipEpsilon(nn::Scalar progress, nn::Scalar initial = kInitialClipEpsilon) {
  return initial * (1.0 - std::clamp(progress, nn::Scalar{0}, nn::Scalar{1}));
}

// Returns c_ent(episode) = initial * decay^episode, episode counted from 0 over the whole run.
// REQUIRES: episode >= 0.
inline nn::Scalar EntropyCoefficient(int64_t episode, nn::Scalar initial = kInitialEntropyCoef,
                                     nn::Scalar decay = kEntropyDecayPerEpisode) {
  return initial * std::pow(decay, static_cast<nn::Scalar>(episode));
}

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_SCHEDULES_H_
