#include "core/experiment/method.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/align/ewc.h"

namespace scfl::experiment {
namespace {

MethodSpec Mappo(std::string name, std::string description, AdvantageMode advantages,
                 LocalMode local, AggregationMode aggregation, TemporalMode temporal,
                 nn::Scalar ewc_lambda = 0.0) {
  MethodSpec m;
  m.name = std::move(name);
  m.description = std::move(description);
  m.learner = LearnerKind::kMappo;
  m.advantages = advantages;
  m.local = local;
  m.aggregation = aggregation;
  m.temporal = temporal;
  m.ewc = ewc_lambda > 0.0;
  m.ewc_lambda = ewc_lambda;
  return m;
}

MethodSpec Baseline(std::string name, std::string description, LearnerKind learner) {
  MethodSpec m;
  m.name = std::move(name);
  m.description = std::move(description);
  m.learner = learner;
  m.advantages = AdvantageMode::kScalarised;
  m.local = LocalMode::kWeightedSum;
  m.aggregation = AggregationMode::kFedAvg;
  m.temporal = TemporalMode::kNone;
  return m;
}

MethodSpec Placed(MethodSpec m) {
  m.place_at_reset = true;
  return m;
}

std::vector<MethodSpec> BuildRegistry() {
  using A = AdvantageMode;
  using L = LocalMode;
  using G = AggregationMode;
  using T = TemporalMode;
  return {
      Mappo("scfl", "SCFL: GDPO pairwise projection, cosine aggregation, temporal projection",
            A::kVector, L::kPairwiseProjection, G::kCosine, T::kSequential),
      Mappo("scfl_no_temporal", "SCFL without temporal projection (no Stage 3)", A::kVector,
            L::kPairwiseProjection, G::kCosine, T::kNone),
      Mappo("scfl_no_local_moo", "SCFL without local MOO: g_i = sum_k w_k g_ik, no projection",
            A::kVector, L::kWeightedSum, G::kCosine, T::kSequential),
      Mappo("scfl_no_spatial", "SCFL without spatial aggregation: FedAvg instead of Stage 2",
            A::kVector, L::kPairwiseProjection, G::kFedAvg, T::kSequential),
      Mappo("scfl_exact",
            "SCFL with the exact multi-anchor projection of Stage 3 (a small QP, as GEM does)",
            A::kVector, L::kPairwiseProjection, G::kCosine, T::kExact),
      Mappo("scfl_soft",
            "SCFL with the soft Stage 3 projection (strength training.soft_beta, the paper's future work)",
            A::kVector, L::kPairwiseProjection, G::kCosine, T::kSoft),
      Mappo("fed_mappo_ewc", "Fed-MAPPO w/ EWC: scalarised advantage, FedAvg, EWC lambda 10",
            A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone, align::kEwcLambda),
      Mappo("fed_mappo", "Vanilla Fed-MAPPO: scalarised advantage, FedAvg", A::kScalarised,
            L::kWeightedSum, G::kFedAvg, T::kNone),
      Baseline("fed_maddpg", "Fed-MADDPG: centralised Q, Gumbel-softmax actors, FedAvg",
               LearnerKind::kMaddpg),
      Placed(Baseline("static_kmeans",
                      "Static K-means: UAVs placed at the k-means++ centroids at every reset, hover",
                      LearnerKind::kStaticKmeans)),
      Baseline("kmeans_flying",
               "K-means flying: from the initial positions, fly to the k-means++ centroids, hover",
               LearnerKind::kStaticKmeans),
  };
}

}  // namespace

const std::vector<MethodSpec>& Methods() {
  static const std::vector<MethodSpec>* const kRegistry = new std::vector<MethodSpec>(BuildRegistry());
  return *kRegistry;
}

std::vector<std::string> MethodNames() {
  std::vector<std::string> names;
  for (const MethodSpec& m : Methods()) names.push_back(m.name);
  return names;
}

absl::StatusOr<MethodSpec> FindMethod(std::string_view name) {
  for (const MethodSpec& m : Methods()) {
    if (m.name == name) return m;
  }
  return absl::InvalidArgumentError(absl::StrCat("method: unknown method '", std::string(name),
                                                 "'; valid methods: ",
                                                 absl::StrJoin(MethodNames(), ", ")));
}

std::string_view ToString(LearnerKind kind) {
  switch (kind) {
    case LearnerKind::kMappo: return "mappo";
    case LearnerKind::kMaddpg: return "maddpg";
    case LearnerKind::kStaticKmeans: return "static_kmeans";
  }
  return "?";
}

std::string_view ToString(AdvantageMode mode) {
  switch (mode) {
    case AdvantageMode::kVector: return "vector";
    case AdvantageMode::kScalarised: return "scalarised";
  }
  return "?";
}

std::string_view ToString(LocalMode mode) {
  switch (mode) {
    case LocalMode::kPairwiseProjection: return "pairwise_projection";
    case LocalMode::kWeightedSum: return "weighted_sum";
  }
  return "?";
}

std::string_view ToString(AggregationMode mode) {
  switch (mode) {
    case AggregationMode::kCosine: return "cosine";
    case AggregationMode::kFedAvg: return "fedavg";
  }
  return "?";
}

std::string_view ToString(TemporalMode mode) {
  switch (mode) {
    case TemporalMode::kNone: return "none";
    case TemporalMode::kSequential: return "sequential";
    case TemporalMode::kExact: return "exact";
    case TemporalMode::kSoft: return "soft";
  }
  return "?";
}

}  // namespace scfl::experiment
