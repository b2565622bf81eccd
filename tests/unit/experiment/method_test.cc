#include "core/experiment/method.h"

#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

TEST(MethodRegistryTest, NamesThePapersEightMethodsAndTheExtensions) {
  EXPECT_THAT(MethodNames(),
              ElementsAre("scfl", "scfl_no_temporal", "scfl_no_local_moo", "scfl_no_spatial",
                          "scfl_exact", "scfl_soft", "fed_mappo_ewc", "fed_mappo", "fed_maddpg",
                          "static_kmeans", "kmeans_flying"));
  EXPECT_EQ(Methods().size(), 11u);
  // Only static_kmeans is placed at its centroids (SPEC 8); kmeans_flying flies there.
  for (const MethodSpec& m : Methods()) EXPECT_EQ(m.place_at_reset, m.name == "static_kmeans") << m.name;
}

TEST(MethodRegistryTest, FindReturnsTheEntryOfThatName) {
  for (const std::string& name : MethodNames()) {
    auto m = FindMethod(name);
    ASSERT_TRUE(m.ok()) << m.status();
    EXPECT_EQ(m->name, name);
    EXPECT_FALSE(m->description.empty());
  }
}

struct Expected {
  const char* name;
  LearnerKind learner;
  AdvantageMode advantages;
  LocalMode local;
  AggregationMode aggregation;
  TemporalMode temporal;
  bool ewc;
  double ewc_lambda;
};

TEST(MethodRegistryTest, EachMethodMapsToItsDocumentedStages) {
  using A = AdvantageMode;
  using L = LocalMode;
  using G = AggregationMode;
  using T = TemporalMode;
  using K = LearnerKind;
  const Expected table[] = {
      {"scfl", K::kMappo, A::kVector, L::kPairwiseProjection, G::kCosine, T::kSequential, false, 0},
      {"scfl_no_temporal", K::kMappo, A::kVector, L::kPairwiseProjection, G::kCosine, T::kNone,
       false, 0},
      {"scfl_no_local_moo", K::kMappo, A::kVector, L::kWeightedSum, G::kCosine, T::kSequential,
       false, 0},
      {"scfl_no_spatial", K::kMappo, A::kVector, L::kPairwiseProjection, G::kFedAvg,
       T::kSequential, false, 0},
      {"scfl_exact", K::kMappo, A::kVector, L::kPairwiseProjection, G::kCosine, T::kExact, false,
       0},
      {"scfl_soft", K::kMappo, A::kVector, L::kPairwiseProjection, G::kCosine, T::kSoft, false, 0},
      {"fed_mappo_ewc", K::kMappo, A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone, true,
       10.0},
      {"fed_mappo", K::kMappo, A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone, false, 0},
      {"fed_maddpg", K::kMaddpg, A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone, false, 0},
      {"static_kmeans", K::kStaticKmeans, A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone,
       false, 0},
      {"kmeans_flying", K::kStaticKmeans, A::kScalarised, L::kWeightedSum, G::kFedAvg, T::kNone,
       false, 0},
  };
  for (const Expected& e : table) {
    SCOPED_TRACE(e.name);
    auto m = FindMethod(e.name);
    ASSERT_TRUE(m.ok()) << m.status();
    EXPECT_EQ(m->learner, e.learner);
    EXPECT_EQ(m->advantages, e.advantages);
    EXPECT_EQ(m->local, e.local);
    EXPECT_EQ(m->aggregation, e.aggregation);
    EXPECT_EQ(m->temporal, e.temporal);
    EXPECT_EQ(m->ewc, e.ewc);
    EXPECT_DOUBLE_EQ(m->ewc_lambda, e.ewc_lambda);
  }
}

TEST(MethodRegistryTest, UnknownNameIsRefusedWithTheValidNamesListed) {
  auto m = FindMethod("scfl_v2");
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(m.status().message(), HasSubstr("scfl_v2"));
  for (const std::string& name : MethodNames()) {
    EXPECT_THAT(m.status().message(), HasSubstr(name));
  }
  EXPECT_FALSE(FindMethod("").ok());
  EXPECT_FALSE(FindMethod("SCFL").ok());  // names are case-sensitive keys
}

TEST(MethodRegistryTest, StageNamesAreDistinct) {
  EXPECT_NE(ToString(TemporalMode::kNone), ToString(TemporalMode::kSequential));
  EXPECT_NE(ToString(TemporalMode::kExact), ToString(TemporalMode::kSoft));
  EXPECT_NE(ToString(AggregationMode::kCosine), ToString(AggregationMode::kFedAvg));
  EXPECT_NE(ToString(LocalMode::kPairwiseProjection), ToString(LocalMode::kWeightedSum));
  EXPECT_NE(ToString(AdvantageMode::kVector), ToString(AdvantageMode::kScalarised));
  EXPECT_EQ(ToString(LearnerKind::kMaddpg), "maddpg");
}

}  // namespace
}  // namespace scfl::experiment
