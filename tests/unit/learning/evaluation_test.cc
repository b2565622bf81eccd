// Frozen-policy evaluation (SPEC 9) and the K-means baselines' episode start (SPEC 8).
#include "core/experiment/evaluation.h"

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/baselines/placement.h"
#include "core/experiment/config.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/embedded.h"
#include "core/experiment/run_options.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

RunOptions SmallOptions(uint64_t seed) {
  RunOptions o;
  o.env.num_uavs = 3;
  o.env.initial_xy = {{500, 500}, {1500, 500}, {1000, 1500}};
  o.env.horizon = 30;
  o.chain.phases = {env::UrbanPhase(40, 2), env::RuralPhase(30, 2)};
  o.seed = seed;
  o.interval = 15;
  o.epochs = 2;
  o.minibatch = 16;
  o.actor_hidden = {16, 16};
  o.critic_hidden = {16, 16};
  o.critic_epochs = 1;
  o.critic_minibatch = 16;
  o.maddpg.actor_hidden = {16, 16};
  o.maddpg.critic_hidden = {16, 16};
  o.maddpg.batch_size = 8;
  o.maddpg.warmup = 8;
  o.maddpg.replay_capacity = 100;
  return o;
}

std::vector<EvaluationRow> Evaluate(const RunOptions& o, const std::string& method,
                                    const PolicySource& source, int phase, int episodes) {
  const MethodSpec m = *FindMethod(method);
  absl::StatusOr<std::unique_ptr<FrozenPolicy>> policy = LoadPolicy(o, m, source);
  EXPECT_TRUE(policy.ok()) << policy.status();
  if (!policy.ok()) return {};
  absl::StatusOr<std::vector<EvaluationRow>> rows =
      EvaluatePolicy(o, m, phase, episodes, "t", **policy);
  EXPECT_TRUE(rows.ok()) << rows.status();
  return rows.ok() ? *rows : std::vector<EvaluationRow>{};
}

std::vector<std::string> Lines(const std::vector<EvaluationRow>& rows) {
  std::vector<std::string> out;
  for (const EvaluationRow& r : rows) out.push_back(EvaluationCsvLine(r));
  return out;
}

TEST(EvaluationTest, GreedyEvaluationIsDeterministicAndSampledDiffers) {
  const RunOptions o = SmallOptions(3);
  const auto a = Evaluate(o, "scfl", {}, 0, 3);
  const auto b = Evaluate(o, "scfl", {}, 0, 3);
  ASSERT_EQ(a.size(), 3u);
  EXPECT_EQ(Lines(a), Lines(b));
  const auto s1 = Evaluate(o, "scfl", {.checkpoint = std::nullopt, .sampled = true}, 0, 3);
  const auto s2 = Evaluate(o, "scfl", {.checkpoint = std::nullopt, .sampled = true}, 0, 3);
  EXPECT_EQ(Lines(s1), Lines(s2));  // sampled, but from the evaluation's own streams
  EXPECT_NE(Lines(a), Lines(s1));
  for (const EvaluationRow& r : a) {
    EXPECT_EQ(r.policy, "untrained");
    EXPECT_EQ(r.episode.phase, "urban");
    EXPECT_EQ(r.episode.num_users, 40);
  }
}

TEST(EvaluationTest, UntrainedPolicyEqualsTheRunsInitialCheckpoint) {
  for (const char* method : {"scfl", "fed_maddpg"}) {
    SCOPED_TRACE(method);
    const RunOptions o = SmallOptions(4);
    absl::StatusOr<std::string> initial = InitialCheckpoint(o, *FindMethod(method));
    ASSERT_TRUE(initial.ok()) << initial.status();
    for (bool sampled : {false, true}) {
      const auto untrained = Evaluate(o, method, {.checkpoint = std::nullopt, .sampled = sampled}, 1, 2);
      const auto from_ckpt = Evaluate(o, method, {.checkpoint = *initial, .sampled = sampled}, 1, 2);
      ASSERT_EQ(untrained.size(), 2u);
      ASSERT_EQ(from_ckpt.size(), 2u);
      for (size_t e = 0; e < untrained.size(); ++e) {
        EXPECT_EQ(untrained[e].policy, "untrained");
        EXPECT_EQ(from_ckpt[e].policy, "trained");
        EXPECT_EQ(untrained[e].episode.kpis.coverage, from_ckpt[e].episode.kpis.coverage);
        EXPECT_EQ(untrained[e].episode.total_reward, from_ckpt[e].episode.total_reward);
        EXPECT_EQ(untrained[e].episode.violations, from_ckpt[e].episode.violations);
      }
    }
  }
}

TEST(EvaluationTest, TrainedCheckpointActsDifferentlyFromUntrained) {
  RunOptions o = SmallOptions(5);
  o.actor_lr = 3e-3;
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> t = EmbeddedRun::Create(o, *FindMethod("scfl"));
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_TRUE((*t)->Run({}).ok());
  const std::string trained = (*t)->server()->Save();
  const auto a = Evaluate(o, "scfl", {.checkpoint = trained, .sampled = false}, 0, 4);
  const auto b = Evaluate(o, "scfl", {}, 0, 4);
  ASSERT_EQ(a.size(), 4u);
  EXPECT_NE(Lines(a), Lines(b));
  // The same users: the number of users and everything the policy cannot change is shared; the
  // untrained policy's users do not depend on the checkpoint.
  for (size_t e = 0; e < a.size(); ++e) EXPECT_EQ(a[e].episode.num_users, b[e].episode.num_users);
}

TEST(EvaluationTest, CheckpointWithAnotherObservationSizeIsRefusedNamingBothSizes) {
  RunOptions small = SmallOptions(6);
  RunOptions wide = small;
  wide.env.obs_grid = 5;
  const int small_obs = env::ObservationSize(small.env);
  const int wide_obs = env::ObservationSize(wide.env);
  ASSERT_NE(small_obs, wide_obs);
  absl::StatusOr<std::string> ckpt = InitialCheckpoint(small, *FindMethod("scfl"));
  ASSERT_TRUE(ckpt.ok());
  absl::StatusOr<std::unique_ptr<FrozenPolicy>> p =
      LoadPolicy(wide, *FindMethod("scfl"), {.checkpoint = *ckpt, .sampled = false});
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(p.status().message()),
              HasSubstr(absl::StrCat("observation size is ", small_obs, ", this server's is ",
                                     wide_obs)));
  // A method mismatch and garbage are refused too.
  EXPECT_FALSE(LoadPolicy(small, *FindMethod("fed_mappo"), {.checkpoint = *ckpt}).ok());
  EXPECT_FALSE(LoadPolicy(small, *FindMethod("scfl"), {.checkpoint = std::string("junk")}).ok());
  EXPECT_FALSE(LoadPolicy(small, *FindMethod("fed_maddpg"), {.checkpoint = *ckpt}).ok());
}

TEST(EvaluationTest, EvaluationUsersAreNotTrainingUsers) {
  const RunOptions o = SmallOptions(7);
  env::SwarmEnv env(o.env);
  std::vector<Eigen::Matrix2Xd> training;
  for (int e = 0; e < 4; ++e) {
    ASSERT_TRUE(env.Reset(env::EpisodeSeed(o.seed, e), o.chain.phases[0]).ok());
    training.push_back(env.users().positions());
  }
  for (int e = 0; e < 4; ++e) {
    ASSERT_TRUE(env.Reset(EvaluationEpisodeSeed(o.seed, 0, e), o.chain.phases[0]).ok());
    for (const auto& t : training) EXPECT_FALSE(t.isApprox(env.users().positions()));
  }
  EXPECT_NE(EvaluationEpisodeSeed(o.seed, 0, 0), EvaluationEpisodeSeed(o.seed, 1, 0));
  EXPECT_NE(EvaluationEpisodeSeed(o.seed, 0, 0), EvaluationEpisodeSeed(o.seed + 1, 0, 0));
}

TEST(EvaluationTest, EvaluateAfterTaskGivesTheMatrixRows) {
  const RunOptions o = SmallOptions(8);
  absl::StatusOr<std::string> ckpt = InitialCheckpoint(o, *FindMethod("scfl"));
  ASSERT_TRUE(ckpt.ok());
  auto rows = EvaluateAfterTask(o, *FindMethod("scfl"), "urban", *ckpt, 2, false);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(rows->size(), 2u * 2u * 2u);  // phases x {trained, untrained} x episodes
  EXPECT_EQ((*rows)[0].episode.phase, "urban");
  EXPECT_EQ((*rows)[0].policy, "trained");
  EXPECT_EQ((*rows)[2].policy, "untrained");
  EXPECT_EQ((*rows)[4].episode.phase, "rural");
  for (const auto& r : *rows) EXPECT_EQ(r.after_task, "urban");
  // K-means learns nothing: one policy, "trained".
  auto km = EvaluateAfterTask(o, *FindMethod("static_kmeans"), "urban", std::nullopt, 2, false);
  ASSERT_TRUE(km.ok()) << km.status();
  ASSERT_EQ(km->size(), 4u);
  for (const auto& r : *km) EXPECT_EQ(r.policy, "trained");
}

TEST(KmeansBaselinesTest, StaticKmeansStartsEveryEpisodeAtItsCentroids) {
  const RunOptions o = SmallOptions(9);
  const MethodSpec placed = *FindMethod("static_kmeans");
  ASSERT_TRUE(placed.place_at_reset);
  env::SwarmEnv env(o.env);
  for (int e = 0; e < 5; ++e) {
    const uint64_t seed = env::EpisodeSeed(o.seed, e);
    ASSERT_TRUE(StartEpisode(o, placed, seed, o.chain.phases[0], env).ok());
    // The deployment is the centroids of this episode's users at 100 m (C3 kept).
    Rng rng = Rng::Stream(seed, "kmeans/placement");
    Eigen::Matrix3Xd initial(3, o.env.num_uavs);
    for (int i = 0; i < o.env.num_uavs; ++i) {
      initial.col(i) << o.env.initial_xy[i].x(), o.env.initial_xy[i].y(), o.env.h_init_m;
    }
    absl::StatusOr<Eigen::MatrixXd> want = baselines::CentroidDeployment(
        o.env, initial, env.users().positions(), o.kmeans_altitude_m, rng);
    ASSERT_TRUE(want.ok());
    EXPECT_TRUE(Eigen::MatrixXd(env.uav_positions()).isApprox(*want, 1e-12));
    EXPECT_FALSE(Eigen::MatrixXd(env.uav_positions()).isApprox(initial, 1e-3));
    // Each UAV sits at the centroid of some users: closer to its nearest user than 300 m.
    for (int i = 0; i < o.env.num_uavs; ++i) {
      double nearest = 1e18;
      for (int u = 0; u < env.users().size(); ++u) {
        nearest = std::min(nearest, (env.users().positions().col(u) -
                                     env.uav_positions().col(i).head<2>()).norm());
      }
      EXPECT_LT(nearest, 300.0) << "UAV " << i;
    }
  }
  // Through the loop: placed UAVs hover (no move, hence no violation).
  auto rows = RunEmbedded(o, placed);
  ASSERT_TRUE(rows.ok()) << rows.status();
  for (const auto& r : *rows) EXPECT_EQ(r.violations, 0);
}

TEST(KmeansBaselinesTest, KmeansFlyingReachesItsCentroids) {
  RunOptions o = SmallOptions(10);
  o.env.horizon = 200;
  const MethodSpec flying = *FindMethod("kmeans_flying");
  ASSERT_FALSE(flying.place_at_reset);
  env::SwarmEnv env(o.env);
  for (int e = 0; e < 3; ++e) {
    ASSERT_TRUE(StartEpisode(o, flying, env::EpisodeSeed(o.seed, e), o.chain.phases[0], env).ok());
    // Starts at the initial positions.
    EXPECT_DOUBLE_EQ(env.uav_positions()(0, 0), o.env.initial_xy[0].x());
    Rng rng = Rng::Stream(o.seed, "kmeans").Child(e);
    absl::StatusOr<baselines::KmeansPlan> plan = baselines::PlanKmeans(
        o.env, env.uav_positions(), env.users().positions(),
        o.kmeans_altitude_m, false, rng);
    ASSERT_TRUE(plan.ok());
    for (int t = 0; t < o.env.horizon; ++t) {
      ASSERT_TRUE(env.Step(baselines::StaticKMeansActions(env.uav_positions(),
                                                          plan->targets, plan->target_of_uav,
                                                          baselines::StepsOf(o.env)))
                      .ok());
    }
    for (int i = 0; i < o.env.num_uavs; ++i) {
      const Eigen::Vector3d target = plan->targets.col(plan->target_of_uav[i]);
      EXPECT_LE((env.uav_positions().col(i) - target).cwiseAbs().maxCoeff(), 5.0 + 1e-9)
          << "episode " << e << " UAV " << i;
    }
  }
}

TEST(FixedLayoutTest, UsersSeedGivesEveryEpisodeTheSameUsers) {
  RunOptions o = SmallOptions(11);
  env::SwarmEnv env(o.env);
  env::PhaseSpec phase = o.chain.phases[0];
  ASSERT_TRUE(env.Reset(env::EpisodeSeed(o.seed, 0), phase).ok());
  const Eigen::Matrix2Xd a = env.users().positions();
  ASSERT_TRUE(env.Reset(env::EpisodeSeed(o.seed, 1), phase).ok());
  EXPECT_FALSE(a.isApprox(env.users().positions()));  // the paper: new users every episode
  phase.users_seed = 5;
  ASSERT_TRUE(env.Reset(env::EpisodeSeed(o.seed, 0), phase).ok());
  const Eigen::Matrix2Xd b = env.users().positions();
  ASSERT_TRUE(env.Step(std::vector<int>(o.env.num_uavs, 0)).ok());
  const Eigen::Matrix2Xd b1 = env.users().positions();
  ASSERT_TRUE(env.Reset(EvaluationEpisodeSeed(o.seed, 0, 3), phase).ok());
  EXPECT_EQ(b, env.users().positions());  // same layout in training and evaluation episodes
  ASSERT_TRUE(env.Step(std::vector<int>(o.env.num_uavs, 0)).ok());
  EXPECT_EQ(b1, env.users().positions());  // and the same mobility
  // The config key round-trips.
  absl::StatusOr<RunConfig> c =
      ParseRunConfig("chain: [{preset: urban, episodes: 3, users_seed: 9}]");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->run.chain.phases[0].users_seed, 9u);
  absl::StatusOr<RunConfig> back = ParseRunConfig(ToYaml(*c));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->run.chain.phases[0].users_seed, 9u);
  EXPECT_FALSE(ParseRunConfig("chain: [{preset: urban, users_seed: -1}]").ok());
}

TEST(EvaluationConfigTest, KeysParseRoundTripAndRefuseBadValues) {
  absl::StatusOr<RunConfig> c = ParseRunConfig("evaluation: {episodes: 3, mode: sampled}");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->evaluation.episodes, 3);
  EXPECT_TRUE(c->evaluation.sampled);
  absl::StatusOr<RunConfig> back = ParseRunConfig(ToYaml(*c));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->evaluation.episodes, 3);
  EXPECT_TRUE(back->evaluation.sampled);
  EXPECT_EQ(ParseRunConfig("").value().evaluation.episodes, 10);
  auto bad = ParseRunConfig("evaluation: {mode: best}");
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("evaluation.mode"));
  bad = ParseRunConfig("evaluation: {episodes: -2}");
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("evaluation.episodes"));
}

}  // namespace
}  // namespace scfl::experiment
