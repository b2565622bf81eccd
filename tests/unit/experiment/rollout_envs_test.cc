// training.rollout_envs (SPEC 8; MAPPO's parallel rollouts): E env copies in lockstep.
//   - Config: the key parses and round-trips; 0, 65, phases and checkpoint cadences that are not
//     multiples of E are refused naming the key.
//   - RolloutEnvs: copy c after Reset(e) is, step for step, the single env of chain episode e + c;
//     a bad action in any copy moves no copy; a group must start at a multiple of E; the central
//     planners run one copy.
//   - GbsServer: with E copies the advantages are each copy's own GAE (equal to a server with one
//     copy run on that copy alone), in the agents' storage order (row t E + c).
//   - UavAgent: acts for the E copies through one batched forward (greedy actions and
//     log-probabilities are the single-observation ones), stores a step's E transitions in copy
//     order, refuses wrong shapes and the one-copy Step, changing nothing.
//   - The loop (embedded): the chain's episodes over all copies, rows in episode order, an
//     interval's rounds counted on the group's first row, the env-step budget unchanged.
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "core/common/random.h"
#include "core/env/task_chain.h"
#include "core/experiment/agent.h"
#include "core/experiment/config.h"
#include "core/experiment/embedded.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/rollout_envs.h"
#include "core/experiment/run_options.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/unit/experiment/config_test_util.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;
using scfl::testing::ConfigErrorOf;
using scfl::testing::ParseOrDie;

// Two UAVs, 20-step episodes, 10-step intervals, two phases of `episodes` each.
std::string Yaml(int copies, int episodes = 4) {
  return absl::StrCat("run: {method: scfl, seed: 5}\n", R"(env:
  num_uavs: 2
  initial_xy: [[600, 700], [1400, 1300]]
  horizon: 20
chain:
)",
                      "  - {preset: urban, episodes: ", episodes, ", users: {num_users: 10}}\n",
                      "  - {preset: rural, episodes: ", episodes, ", users: {num_users: 12}}\n",
                      R"(training:
  interval: 10
  epochs: 2
  minibatch: 8
  actor_hidden: [16, 16]
  critic_hidden: [16, 16]
  critic_epochs: 2
  critic_minibatch: 8
)",
                      "  rollout_envs: ", copies, "\ncheckpoint: {every_episodes: ", copies, "}\n");
}

MethodSpec Method(const std::string& name) { return *FindMethod(name); }

TEST(RolloutEnvsConfigTest, KeyParsesRoundTripsAndIsRefusedNamingIt) {
  const RunConfig c = ParseOrDie(Yaml(2));
  EXPECT_EQ(c.run.rollout_envs, 2);
  EXPECT_EQ(ParseOrDie(ToYaml(c)).run.rollout_envs, 2);
  EXPECT_EQ(ParseOrDie(Yaml(1)).run.rollout_envs, 1);
  EXPECT_EQ(RunConfig{}.run.rollout_envs, 1);  // the default: one env, the first build
  EXPECT_THAT(ConfigErrorOf(Yaml(0)), StartsWith("training.rollout_envs: "));
  EXPECT_THAT(ConfigErrorOf(Yaml(65)), StartsWith("training.rollout_envs: "));
  EXPECT_THAT(ConfigErrorOf(Yaml(2, 3)), StartsWith("chain.0.episodes: 3 is not a multiple of "
                                                    "training.rollout_envs = 2"));
  EXPECT_THAT(ConfigErrorOf(Yaml(2), {"checkpoint.every_episodes=3"}),
              StartsWith("checkpoint.every_episodes: must be a multiple of "
                         "training.rollout_envs = 2"));
  EXPECT_EQ(ConfigErrorOf(Yaml(2), {"checkpoint.every_episodes=0"}), "");  // no resume states
  RunOptions o = c.run;
  o.rollout_envs = 0;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("training.rollout_envs"));
}

TEST(RolloutEnvsTest, CopyCIsTheSingleEnvOfEpisodeEPlusC) {
  const RunConfig three = ParseOrDie(Yaml(3, 6));
  RunOptions one_options = three.run;
  one_options.rollout_envs = 1;
  const MethodSpec scfl = Method("scfl");
  absl::StatusOr<RolloutEnvs> envs = RolloutEnvs::Create(three.run, scfl);
  ASSERT_TRUE(envs.ok()) << envs.status();
  ASSERT_EQ(envs->copies(), 3);
  const int n = three.run.env.num_uavs;
  const int group = 6;  // the rural phase's first group: copies on episodes 6, 7, 8
  ASSERT_TRUE(envs->Reset(group).ok());
  std::vector<RolloutEnvs> singles;
  for (int c = 0; c < 3; ++c) {
    absl::StatusOr<RolloutEnvs> single = RolloutEnvs::Create(one_options, scfl);
    ASSERT_TRUE(single.ok());
    ASSERT_EQ(single->copies(), 1);
    ASSERT_TRUE(single->Reset(group + c).ok());
    singles.push_back(*std::move(single));
  }
  Rng rng(11);
  std::vector<int> actions(3 * n), one(n);
  for (int t = 0; t <= three.run.env.horizon; ++t) {
    for (int c = 0; c < 3; ++c) {
      SCOPED_TRACE(absl::StrCat("t ", t, " copy ", c));
      const env::StepResult& a = envs->env(c).last();
      const env::StepResult& b = singles[c].env(0).last();
      EXPECT_TRUE(a.observations == b.observations);
      EXPECT_TRUE(a.state == b.state);
      EXPECT_TRUE(envs->env(c).users().positions() == singles[c].env(0).users().positions());
      if (t > 0) {
        EXPECT_TRUE(a.rewards == b.rewards);
        EXPECT_EQ(a.kpis.coverage, b.kpis.coverage);
        EXPECT_EQ(a.total_reward, b.total_reward);
        EXPECT_EQ(a.done, b.done);
      }
    }
    if (t == three.run.env.horizon) break;
    for (int& a : actions) a = static_cast<int>(rng.Uniform() * env::kNumActions);
    ASSERT_TRUE(envs->Step(actions).ok());
    for (int c = 0; c < 3; ++c) {
      one.assign(actions.begin() + c * n, actions.begin() + (c + 1) * n);
      ASSERT_TRUE(singles[c].Step(one).ok());
    }
  }
  // The copies run different episodes: their users differ.
  EXPECT_FALSE(envs->env(0).users().positions() == envs->env(1).users().positions());
  // Past the horizon every copy refuses.
  EXPECT_EQ(envs->Step(actions).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(RolloutEnvsTest, RefusalsChangeNoCopy) {
  const RunConfig c = ParseOrDie(Yaml(2));
  absl::StatusOr<RolloutEnvs> envs = RolloutEnvs::Create(c.run, Method("scfl"));
  ASSERT_TRUE(envs.ok());
  std::vector<int> actions(4, 1);
  EXPECT_EQ(envs->Step(actions).code(), absl::StatusCode::kFailedPrecondition);  // before Reset
  EXPECT_EQ(envs->Reset(1).code(), absl::StatusCode::kInvalidArgument);  // not a group's start
  EXPECT_EQ(envs->Reset(8).code(), absl::StatusCode::kInvalidArgument);  // beyond the chain
  ASSERT_TRUE(envs->Reset(2).ok());
  EXPECT_EQ(envs->first_episode(), 2);
  const Eigen::MatrixXd before0 = envs->env(0).last().observations;
  const Eigen::MatrixXd before1 = envs->env(1).last().observations;
  actions[3] = 7;  // copy 1, UAV 1: not an action
  const absl::Status bad = envs->Step(actions);
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.message()), HasSubstr("copy 1, UAV 1"));
  EXPECT_THAT(std::string(envs->Step({1, 1}).message()), HasSubstr("2 UAVs x 2 env copies"));
  EXPECT_EQ(envs->t(), 0);
  EXPECT_TRUE(envs->env(0).last().observations == before0);
  EXPECT_TRUE(envs->env(1).last().observations == before1);
  // The central planners step one copy whatever the key says.
  EXPECT_EQ(RolloutCopies(c.run, Method("fed_maddpg")), 1);
  EXPECT_EQ(RolloutCopies(c.run, Method("kmeans_flying")), 1);
  EXPECT_EQ(RolloutCopies(c.run, Method("fed_mappo")), 2);
}

// |a - b| <= tol max(1, |b|) for every entry.
::testing::AssertionResult AllNear(const nn::Matrix& a, const nn::Matrix& b, double tol) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    return ::testing::AssertionFailure() << "sizes differ";
  }
  for (Eigen::Index r = 0; r < a.rows(); ++r) {
    for (Eigen::Index c = 0; c < a.cols(); ++c) {
      const double x = a(r, c), y = b(r, c);
      if (!(std::abs(x - y) <= tol * std::max(1.0, std::abs(y)))) {
        return ::testing::AssertionFailure() << "(" << r << ", " << c << "): " << x << " vs " << y;
      }
    }
  }
  return ::testing::AssertionSuccess();
}

TEST(RolloutEnvsGbsTest, AdvantagesAreEachCopysOwnGaeInStorageOrder) {
  const RunConfig c = ParseOrDie(Yaml(2));
  const MethodSpec scfl = Method("scfl");
  GbsServerOptions two = ServerOptionsOf(c.run);
  GbsServerOptions one = two;
  one.rollout_envs = 1;
  const int t_count = 6, k = 5, sd = two.state_dim, n = two.num_agents;
  Rng rng(3);
  auto random = [&](int rows, int cols) {
    nn::Matrix m(rows, cols);
    for (Eigen::Index j = 0; j < m.size(); ++j) m.data()[j] = static_cast<nn::Scalar>(rng.Normal());
    return m;
  };
  const nn::Matrix s0 = random(sd, t_count + 1), s1 = random(sd, t_count + 1);
  std::vector<nn::Matrix> r0, r1, stacked;
  for (int i = 0; i < n; ++i) {
    r0.push_back(random(t_count, k));
    r1.push_back(random(t_count, k));
    nn::Matrix both(2 * t_count, k);
    for (int t = 0; t < t_count; ++t) {
      both.row(2 * t) = r0[i].row(t);
      both.row(2 * t + 1) = r1[i].row(t);
    }
    stacked.push_back(both);
  }
  nn::Matrix states(sd, 2 * (t_count + 1));
  states << s0, s1;
  GbsServer g2 = *GbsServer::Create(two, scfl);
  GbsServer g1a = *GbsServer::Create(one, scfl), g1b = *GbsServer::Create(one, scfl);
  absl::StatusOr<AdvantageSummary> both = g2.ComputeAdvantages(states, stacked, false);
  ASSERT_TRUE(both.ok()) << both.status();
  absl::StatusOr<AdvantageSummary> a0 = g1a.ComputeAdvantages(s0, r0, false);
  absl::StatusOr<AdvantageSummary> a1 = g1b.ComputeAdvantages(s1, r1, false);
  ASSERT_TRUE(a0.ok() && a1.ok());
  for (int i = 0; i < n; ++i) {
    SCOPED_TRACE(absl::StrCat("agent ", i));
    ASSERT_EQ(both->advantages[i].rows(), 2 * t_count);
    nn::Matrix copy0(t_count, k), copy1(t_count, k);
    for (int t = 0; t < t_count; ++t) {
      copy0.row(t) = both->advantages[i].row(2 * t);
      copy1.row(t) = both->advantages[i].row(2 * t + 1);
    }
    // The same critic before the fit; float32 products over more columns may round differently.
    EXPECT_TRUE(AllNear(copy0, a0->advantages[i], 1e-5));
    EXPECT_TRUE(AllNear(copy1, a1->advantages[i], 1e-5));
    // Not one trajectory of 2 T steps: the copies' advantages differ from their stacked GAE's.
    EXPECT_FALSE(AllNear(copy0, a1->advantages[i], 1e-3));
  }
  // The critic took the N E T samples: ceil(2 * 2 * 6 / 8) = 3 minibatches per epoch, 2 epochs.
  EXPECT_EQ(both->critic_steps, 6);
  EXPECT_EQ(a0->critic_steps, 4);
  // Shapes of one copy are refused naming the layout.
  GbsServer g2b = *GbsServer::Create(two, scfl);
  const absl::StatusOr<AdvantageSummary> wrong = g2b.ComputeAdvantages(states, r0, false);
  EXPECT_EQ(wrong.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(wrong.status().message()), HasSubstr("expected E T x K = 12 x 5"));
  const absl::StatusOr<AdvantageSummary> odd =
      g2b.ComputeAdvantages(states.leftCols(2 * t_count + 1), stacked, false);
  EXPECT_THAT(std::string(odd.status().message()), HasSubstr("state_dim x E (T + 1)"));
  EXPECT_EQ(g2b.num_intervals(), 0);
}

TEST(RolloutEnvsAgentTest, ActsThroughOneForwardAndStoresInCopyOrder) {
  RunOptions o = ParseOrDie(Yaml(3, 6)).run;
  o.normalize_observations = false;  // the stored observations are the raw ones
  const MethodSpec scfl = Method("scfl");
  const GbsServer server = *GbsServer::Create(ServerOptionsOf(o), scfl);
  absl::StatusOr<UavAgent> agent = UavAgent::Create(1, o, scfl, server.actor_params());
  ASSERT_TRUE(agent.ok());
  ASSERT_EQ(agent->copies(), 3);
  const int d = agent->obs_dim();
  Rng rng(9);
  nn::Matrix obs(d, 3), reward(5, 3);
  for (Eigen::Index j = 0; j < obs.size(); ++j) obs.data()[j] = static_cast<nn::Scalar>(rng.Normal());
  for (Eigen::Index j = 0; j < reward.size(); ++j) reward.data()[j] = static_cast<nn::Scalar>(j);
  // The one-copy Step is refused; so are the wrong shapes; nothing changes.
  nn::Vector one = obs.col(0);
  EXPECT_EQ(agent->Step(nullptr, false, &one, true).status().code(),
            absl::StatusCode::kFailedPrecondition);
  const nn::Matrix two = obs.leftCols(2);
  EXPECT_THAT(std::string(agent->StepCopies(nullptr, false, &two, true).status().message()),
              HasSubstr("expected obs_dim x E"));
  EXPECT_EQ(agent->actions(), 0);
  absl::StatusOr<const std::vector<Action>*> acted = agent->StepCopies(nullptr, false, &obs, true);
  ASSERT_TRUE(acted.ok()) << acted.status();
  ASSERT_EQ((*acted)->size(), 3u);
  for (int c = 0; c < 3; ++c) {
    Rng unused(0);
    const Action single = *agent->learner().Act(obs.col(c), /*greedy=*/true, unused);
    EXPECT_EQ((**acted)[c].action, single.action) << "copy " << c;
    EXPECT_NEAR((**acted)[c].log_prob, single.log_prob, 1e-5) << "copy " << c;
  }
  const std::vector<Action> first = **acted;
  const nn::Matrix bad_reward = reward.leftCols(1);
  EXPECT_THAT(std::string(agent->StepCopies(&bad_reward, false, nullptr, false).status().message()),
              HasSubstr("expected K x E = 5 x 3"));
  EXPECT_EQ(agent->num_steps(), 0);
  ASSERT_TRUE(agent->StepCopies(&reward, false, &obs, false).ok());
  EXPECT_EQ(agent->num_steps(), 3);  // one lockstep step: E transitions
  EXPECT_EQ(agent->actions(), 6);
  const rl::RolloutBuffer& buffer = agent->learner().buffer();
  const nn::Matrix stored = buffer.Observations();
  const nn::Matrix rewards = buffer.Rewards();
  for (int c = 0; c < 3; ++c) {
    EXPECT_TRUE(stored.col(c) == obs.col(c)) << "copy " << c;
    EXPECT_TRUE(rewards.row(c).transpose() == reward.col(c)) << "copy " << c;
    EXPECT_EQ(buffer.actions()[c], first[c].action);
  }
  // An interval holds E x training.interval transitions.
  for (int t = 1; t < o.interval; ++t) ASSERT_TRUE(agent->StepCopies(&reward, false, &obs, false).ok());
  EXPECT_EQ(agent->num_steps(), 3 * o.interval);
  EXPECT_EQ(agent->StepCopies(&reward, false, nullptr, false).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(RolloutEnvsLoopTest, TheChainsEpisodesRunInGroupsWithTheSameBudget) {
  const RunConfig c = ParseOrDie(Yaml(2));
  const MethodSpec scfl = Method("scfl");
  int64_t steps = 0;
  LoopHooks hooks;
  hooks.on_step = [&](int, int) { ++steps; };
  absl::StatusOr<std::vector<EpisodeRow>> rows = RunEmbedded(c.run, scfl, hooks);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(rows->size(), 8u);
  EXPECT_EQ(steps, 8 * 20);  // the env-step budget of 8 episodes
  // 2 intervals per group x 2 epochs x ceil(2 copies x 10 / 8) = 3 minibatches.
  for (int e = 0; e < 8; ++e) {
    EXPECT_EQ((*rows)[e].episode, e);
    EXPECT_EQ((*rows)[e].phase, e < 4 ? "urban" : "rural");
    EXPECT_EQ((*rows)[e].rounds, e % 2 == 0 ? 12 : 0) << "episode " << e;
  }
  // Deterministic, and not the one-env run.
  absl::StatusOr<std::vector<EpisodeRow>> again = RunEmbedded(c.run, scfl, {});
  ASSERT_TRUE(again.ok());
  RunOptions single = c.run;
  single.rollout_envs = 1;
  absl::StatusOr<std::vector<EpisodeRow>> one = RunEmbedded(single, scfl, {});
  ASSERT_TRUE(one.ok());
  int differ = 0;
  for (int e = 0; e < 8; ++e) {
    EXPECT_EQ(EpisodeCsvLine((*rows)[e]), EpisodeCsvLine((*again)[e]));
    differ += EpisodeCsvLine((*rows)[e]) != EpisodeCsvLine((*one)[e]) ? 1 : 0;
  }
  EXPECT_GT(differ, 0);
  // A planner ignores the copies: its rows are those of the one-env run.
  absl::StatusOr<std::vector<EpisodeRow>> planner = RunEmbedded(c.run, Method("static_kmeans"), {});
  absl::StatusOr<std::vector<EpisodeRow>> planner1 = RunEmbedded(single, Method("static_kmeans"), {});
  ASSERT_TRUE(planner.ok() && planner1.ok());
  for (int e = 0; e < 8; ++e) {
    EXPECT_EQ(EpisodeCsvLine((*planner)[e]), EpisodeCsvLine((*planner1)[e]));
  }
}

}  // namespace
}  // namespace scfl::experiment
