// Running observation normalisation (SPEC 8's learning choice `training.normalize_observations`;
// the PPO implementation detail of Huang et al. 2022 and gym's NormalizeObservation, which MAPPO and
// CleanRL use):
//   x' = clip((x - mu) / sqrt(var + eps), -clip, clip),  eps = 1e-8,
// with mu and var the per-feature mean and POPULATION variance of every raw observation the
// learners acted on so far (align::RewardStats: count, mean, M2, merged by parallel Welford).
//
// The statistics are federated, not per learner: every learner reports the moments of its
// interval's raw observations with its GDPO reward statistics, the GBS merges them (as it merges
// GDPO's, eq. 17) and broadcasts the merged moments back, so all N learners normalise with the
// same statistics. They must: the N UAVs share ONE global actor, and per-learner statistics would
// map UAV 0's position near (500, 500) and UAV 3's near (1500, 1500) to the same normalised input,
// erasing from the shared actor's input what tells the UAVs apart. Only moments travel (never an
// observation). A learner acts on an interval with the statistics it got at the previous
// interval's end (constant within an interval, so the stored observations and log-probabilities
// agree), and the GBS's checkpoint holds them for the frozen evaluation (frozen with the actor).
// With no statistics yet (count 0) the normaliser is the identity.
#ifndef SCFL_CORE_EXPERIMENT_OBS_NORM_H_
#define SCFL_CORE_EXPERIMENT_OBS_NORM_H_

#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/gdpo.h"
#include "core/nn/types.h"

namespace scfl::experiment {

inline constexpr double kObsNormEpsilon = 1e-8;

class ObsNormalizer {
 public:
  // A normaliser of `dim` features clipped at +-clip, with empty statistics (the identity).
  // REQUIRES: dim >= 0, clip > 0.
  ObsNormalizer(int dim, double clip);

  int dim() const { return stats_.num_objectives(); }
  double clip() const { return clip_; }
  const align::RewardStats& stats() const { return stats_; }

  // Normalises with `stats` from now on. Errors (InvalidArgument): stats of another dimension
  // (nothing changes then).
  absl::Status SetStats(const align::RewardStats& stats);

  // out = the normalised columns of `raw` (dim rows; one observation per column). The identity
  // while the statistics are empty. REQUIRES: raw.rows() == dim().
  void Apply(const Eigen::Ref<const nn::Matrix>& raw, nn::Matrix* out) const;
  // The same for one observation (no allocation once *out has dim() entries).
  void Apply(const Eigen::Ref<const nn::Vector>& raw, nn::Vector* out) const;

 private:
  double clip_;
  align::RewardStats stats_;
  nn::Vector mean_;     // mu, in the networks' scalar
  nn::Vector inv_std_;  // 1 / sqrt(var + eps)
  bool identity_ = true;
};

// Checkpoint records of statistics that may be absent (a choice that is off keeps statistics of 0
// features, which align::RewardStats's own record cannot hold): the feature count, then, when it is
// not 0, the RewardStats record. Parse errors: InvalidArgument on truncation or a bad record.
void AppendOptionalStats(const align::RewardStats& stats, std::string* out);
absl::StatusOr<align::RewardStats> ParseOptionalStats(std::string_view* in);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_OBS_NORM_H_
