// Annealing schedules of G-MAPPO (SPEC section 8): the clip range shrinks linearly to 0 over the
// horizon (the run, or each task) and the entropy weight decays geometrically per episode, each
// bounded below by a floor. experiment::ScheduleAt (core/experiment/run_options.h) turns a run's
// options and position in the chain into the progress and episode these take.
#ifndef SCFL_CORE_RL_SCHEDULES_H_
#define SCFL_CORE_RL_SCHEDULES_H_

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace scfl::rl {

// Hyperparameters, in double whatever the networks' scalar is (PPO casts them where they meet a
// network value).

inline constexpr double kInitialClipEpsilon = 0.2;
inline constexpr double kInitialEntropyCoef = 0.05;
inline constexpr double kEntropyDecayPerEpisode = 0.99;

// Returns eps(progress) = initial * (1 - progress), progress = fraction of the run done, clamped
// to [0, 1] (so 0.2 at the start and 0 at the end).
inline double ClipEpsilon(double progress, double initial = kInitialClipEpsilon) {
  return initial * (1.0 - std::clamp(progress, 0.0, 1.0));
}

// Returns c_ent(episode) = initial * decay^episode, episode counted from 0 over the whole run.
// REQUIRES: episode >= 0.
inline double EntropyCoefficient(int64_t episode, double initial = kInitialEntropyCoef,
                                     double decay = kEntropyDecayPerEpisode) {
  return initial * std::pow(decay, static_cast<double>(episode));
}

// Over what the schedules run (training.schedule_horizon).
enum class ScheduleHorizon {
  kRun,   // the whole chain: the clip reaches 0 at the chain's last step (the first build)
  kTask,  // restarted at every task: progress and episode count within the current phase
};

// The schedules' shape: their horizon and floors.
struct ScheduleOptions {
  ScheduleHorizon horizon = ScheduleHorizon::kRun;
  double clip_floor = 0;     // clip = max(clip_floor, annealed clip), in [0, 0.2]
  double entropy_floor = 0;  // c_ent = max(entropy_floor, annealed c_ent), >= 0
};

// The hyperparameters of one interval's rounds.
struct RoundSchedule {
  double clip_epsilon = kInitialClipEpsilon;
  double entropy_coef = kInitialEntropyCoef;
};

// Returns max(clip_floor, ClipEpsilon(progress)) and max(entropy_floor, EntropyCoefficient(episode)),
// progress and episode measured over options.horizon by the caller. With zero floors this is
// exactly ClipEpsilon(progress) and EntropyCoefficient(episode). REQUIRES: episode >= 0.
inline RoundSchedule Anneal(const ScheduleOptions& options, double progress, int64_t episode) {
  return RoundSchedule{std::max(options.clip_floor, ClipEpsilon(progress)),
                       std::max(options.entropy_floor, EntropyCoefficient(episode))};
}

}  // namespace scfl::rl

#endif  // SCFL_CORE_RL_SCHEDULES_H_
