// Frozen-policy evaluation (SPEC 9): a saved policy acts on one phase of the chain with no learning,
// on evaluation episodes whose users come from a stream of their own (never a training episode's).
// It serves Fig. 6 (self-degradation), the continual-learning matrix R[i][j] and every learning
// claim: the paired control for "did it learn" is the run's untrained policy (its initial actor),
// evaluated on the same evaluation episodes.
//
//   evaluation seed of episode e of phase j = EvaluationEpisodeSeed(run seed, j, e)
//     (stream "env/eval" of the run seed, child j, child e; the env's own streams then draw the
//     users and shadowing from it, so every method and policy of a training seed sees the same
//     evaluation users, and a phase's users do not depend on which task was trained last);
//   actions: greedy (argmax of the actor's logits) by default; sampled from the policy with
//     stream "eval/actions" child j child e when asked.
//
// Policies by method kind (the registry decides, FrozenPolicy hides it):
//   G-MAPPO methods: the global actor pi_theta of a GbsServer checkpoint (or of a fresh GbsServer
//     built from the run's options: the untrained actor), shared by every UAV on its own o_i;
//   Fed-MADDPG: the federated actor of the federation's Fed-MADDPG checkpoint (or the initial one);
//   K-means methods: the heuristic itself (nothing learned: `policy` is always "trained");
//     static_kmeans is placed at its centroids at every reset (StartEpisode), kmeans_flying flies.
#ifndef SCFL_CORE_EXPERIMENT_EVALUATION_H_
#define SCFL_CORE_EXPERIMENT_EVALUATION_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/gdpo.h"
#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"
#include "core/experiment/run_options.h"
#include "core/experiment/strategy.h"  // Learns, UsesAgents

namespace scfl::experiment {

// The seed of evaluation episode `episode` of phase `phase_index` (0-based) of a run.
uint64_t EvaluationEpisodeSeed(uint64_t run_seed, int phase_index, int episode);

// Starts an episode of `phase` from `episode_seed` the way every run does: env.Reset, then, for a
// method that places its UAVs (MethodSpec::place_at_reset, static_kmeans), the k-means++ centroid
// placement of baselines::PlaceAtCentroids with the stream "kmeans/placement" of the episode seed.
absl::Status StartEpisode(const RunOptions& options, const MethodSpec& method,
                          uint64_t episode_seed, const env::PhaseSpec& phase, env::SwarmEnv& env);

// A frozen joint policy: N actions from the env's current observations and positions.
class FrozenPolicy {
 public:
  virtual ~FrozenPolicy() = default;
  // Called after every StartEpisode, with the episode's action stream (used when sampling).
  virtual absl::Status Begin(const env::SwarmEnv& env, Rng action_rng) = 0;
  virtual absl::Status Act(const env::SwarmEnv& env, std::vector<int>* actions) = 0;
  // "trained" or "untrained" (the label written in evaluations.csv).
  virtual const std::string& label() const = 0;
};

// Which policy of a run to evaluate.
struct PolicySource {
  // A federation checkpoint (checkpoints/<task>.ckpt of a run folder); nullopt = the run's
  // untrained policy, rebuilt from its options (identical to its initial checkpoint).
  std::optional<std::string> checkpoint;
  bool sampled = false;  // sample actions instead of the argmax
};

// Returns the policy of `method` on `options` from `source`. Errors (InvalidArgument): a
// checkpoint that does not parse or does not fit the options (a different observation size is
// refused naming both sizes); for K-means methods the checkpoint is ignored.
absl::StatusOr<std::unique_ptr<FrozenPolicy>> LoadPolicy(const RunOptions& options,
                                                         const MethodSpec& method,
                                                         const PolicySource& source);

// Evaluates `policy` on `episodes` evaluation episodes of phase `phase_index` of options.chain
// (nothing learns; the env's own streams only). Errors: a bad phase index or episodes < 0, and any
// env / policy error.
absl::StatusOr<std::vector<EvaluationRow>> EvaluatePolicy(const RunOptions& options,
                                                          const MethodSpec& method,
                                                          int phase_index, int episodes,
                                                          const std::string& after_task,
                                                          FrozenPolicy& policy);

// The end-of-phase evaluation of a run (SPEC 9, the continual-learning matrix): after task
// `after_task`, the policy of `checkpoint` (and, for learning methods, the untrained policy) on
// every phase of the chain, `episodes` each. Rows in the order: phases in chain order, trained
// then untrained within a phase.
absl::StatusOr<std::vector<EvaluationRow>> EvaluateAfterTask(const RunOptions& options,
                                                             const MethodSpec& method,
                                                             const std::string& after_task,
                                                             const std::optional<std::string>& checkpoint,
                                                             int episodes, bool sampled);

// Returns the federation checkpoint a learning method's run starts from (what the federation
// service would checkpoint right after Configure): GbsServer::Save() of a fresh server, or the
// Fed-MADDPG federation's format with a fresh FedMaddpg. LoadPolicy of it gives the untrained
// policy. Errors: bad options; FailedPrecondition for a method that learns nothing.
absl::StatusOr<std::string> InitialCheckpoint(const RunOptions& options,
                                              const MethodSpec& method);


}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_EVALUATION_H_
