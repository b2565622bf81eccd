// The method registry (ARCHITECTURE principle 4, STYLE 5): every method the paper compares is one
// MethodSpec, a value that names a choice for each stage of the G-MAPPO pipeline (SPEC section 8).
// UavLearner and GbsServer read these fields; nothing anywhere branches on a method's name, so a
// new method is one more entry in the table of method.cc.
//
//   method             learner  advantages  local (Stage 1)   aggregation  temporal    EWC
//   scfl               MAPPO    vector      pairwise proj.    cosine       sequential  -
//   scfl_no_temporal   MAPPO    vector      pairwise proj.    cosine       none        -
//   scfl_no_local_moo  MAPPO    vector      weighted sum      cosine       sequential  -
//   scfl_no_spatial    MAPPO    vector      pairwise proj.    FedAvg       sequential  -
//   scfl_exact         MAPPO    vector      pairwise proj.    cosine       exact (QP)  -
//   scfl_soft          MAPPO    vector      pairwise proj.    cosine       soft        -
//   fed_mappo_ewc      MAPPO    scalarised  weighted sum      FedAvg       none        lambda 10
//   fed_mappo          MAPPO    scalarised  weighted sum      FedAvg       none        -
//   fed_maddpg         MADDPG   scalarised  -                 FedAvg       none        -
//   static_kmeans      k-means  -           -                 -            none        -   (placed)
//   kmeans_flying      k-means  -           -                 -            none        -   (flies)
#ifndef SCFL_CORE_EXPERIMENT_METHOD_H_
#define SCFL_CORE_EXPERIMENT_METHOD_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::experiment {

// Which agent drives the UAVs.
enum class LearnerKind {
  kMappo,         // G-MAPPO / Fed-MAPPO: UavLearner + GbsServer (on-policy, federated gradients)
  kMaddpg,        // Fed-MADDPG (core/baselines/maddpg.h)
  kStaticKmeans,  // k-means centroids, no learning (core/baselines/placement.h); placed at every
                  // reset or flown to, as MethodSpec::place_at_reset says
};

// What advantage the actor's PPO loss uses.
enum class AdvantageMode {
  kVector,      // one GAE advantage per objective, A_{i,k}, K objective-wise gradients (Stage 1)
  kScalarised,  // one advantage sum_k w_k A_{i,k}, one gradient (K = 1)
};

// How a learner consolidates its objective-wise gradients g_{i,k} (already scaled by w_k).
enum class LocalMode {
  kPairwiseProjection,  // eq. 18 on conflicting pairs in a fresh random order, then sum
  kWeightedSum,         // g_i = sum_k w_k g_{i,k}, no projection
};

// How the GBS combines the clients' gradients (Stage 2).
enum class AggregationMode {
  kCosine,  // eqs. 19-21, omega_i = max(delta, cos(g_i, g_avg))
  kFedAvg,  // plain mean
};

// How the GBS protects earlier tasks (Stage 3, eq. 22).
enum class TemporalMode {
  kNone,        // no anchors, no projection
  kSequential,  // the paper's scheme: anchors one after the other
  kExact,       // the multi-anchor QP (GEM)
  kSoft,        // partial projection, strength GbsServerOptions::soft_beta (training.soft_beta)
};

struct MethodSpec {
  std::string name;         // the registry key, e.g. "scfl"
  std::string description;  // one line for help texts and result files
  LearnerKind learner = LearnerKind::kMappo;
  AdvantageMode advantages = AdvantageMode::kVector;
  LocalMode local = LocalMode::kPairwiseProjection;
  AggregationMode aggregation = AggregationMode::kCosine;
  TemporalMode temporal = TemporalMode::kSequential;
  bool ewc = false;             // EWC consolidation at every task end and its penalty gradient
  nn::Scalar ewc_lambda = 0.0;  // lambda of lambda/2 sum F (theta - theta*)^2 when ewc
  // The UAVs are placed at the k-means++ centroids of the users at every episode reset
  // (static_kmeans, SPEC 8) instead of starting from SwarmConfig.initial_xy.
  bool place_at_reset = false;
};

// Returns every registered method, in the order of the table above.
const std::vector<MethodSpec>& Methods();

// Returns the registered names, in the order of Methods().
std::vector<std::string> MethodNames();

// Returns the method called `name`, or InvalidArgument listing the valid names.
absl::StatusOr<MethodSpec> FindMethod(std::string_view name);

// Returns stable lower-case names of the stage choices (for logs and result files).
std::string_view ToString(LearnerKind kind);
std::string_view ToString(AdvantageMode mode);
std::string_view ToString(LocalMode mode);
std::string_view ToString(AggregationMode mode);
std::string_view ToString(TemporalMode mode);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_METHOD_H_
