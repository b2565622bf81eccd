// Annealing schedules of G-MAPPO (SPEC section 8): the clip range shrinks linearly to 0 over the
// horizon (the run, or each task) and the entropy weight decays geometrically per episode, each
// bounded below by a floor. experiment::ScheduleAt (core/experiment/run_options.h) turns a run's
// options and position in the chain into the progress and episode these take.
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

// Over what the schedules run (training.schedule_horizon).
enum class ScheduleHorizon {
  kRun,   // the whole chain: the clip reaches 0 at the chain's last step (the first build)
  kTask,  // restarted at every task: progress and episode count within the current phase
};

// The schedules' shape: their horizon and floors.
struct ScheduleOptions {
  ScheduleHorizon horizon = ScheduleHorizon::kRun;
  nn::Scalar clip_floor = 0;     // clip = max(clip_floor, annealed clip), in [0, 0.2]
  nn::Scalar entropy_floor = 0;  // c_ent = max(entropy_floor, annealed c_ent), >= 0
};

// The hyperparameters of one interval's rounds.
struct RoundSchedule {
  nn::Scalar clip_epsilon = kInitialClipEpsilon;
  nn::Scalar entropy_coef = kInitialEntropyCoef;
};

// Returns max(clip_floor, ClipEpsilon(progress)) and max(entropy_floor, EntropyCoefficient(episode)),
// progress and episode measured over options.horizon by the caller. With zero floors this is
// exactly ClipEpsilon(progress) and EntropyCoefficient(episode). REQUIRES: episode >= 0.
inline RoundSchedule Anneal(const ScheduleOptions& options, nn::Scalar progress, int64_t episode) {
  return RoundSchedule{std::max(options.clip_floor, ClipEpsilon(progress)),
                       std::max(options.entropy_floor, EntropyCoefficient(episode))};
}

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_SCHEDULES_H_
