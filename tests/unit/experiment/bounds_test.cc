// Hostile values at the trust boundaries (docs/reliability.md, "Hostile input" and "Bounds"): each
// refusal has the right code, names the field, and changes nothing.
#include "core/experiment/bounds.h"

#include <limits>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/experiment/agent.h"
#include "core/experiment/config.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/run_options.h"
#include "core/experiment/scenario.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

RunConfig Smoke(const std::string& method = "scfl") {
  absl::StatusOr<RunConfig> c = LoadRunConfig(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml",
                                              {"run.method=" + method});
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

GbsServer Server(const RunConfig& c) {
  absl::StatusOr<GbsServer> s = GbsServer::Create(ServerOptionsOf(c.run), *FindMethod(c.method));
  EXPECT_TRUE(s.ok()) << s.status();
  return *std::move(s);
}

TEST(BoundsTest, MergeStatsRefusesAHugeMeanAndKeepsItsStatistics) {
  const RunConfig c = Smoke();
  GbsServer server = Server(c);
  Eigen::VectorXd mean = Eigen::VectorXd::Constant(5, 0.5), m2 = Eigen::VectorXd::Constant(5, 1.0);
  ASSERT_TRUE(server.MergeStats({*align::RewardStats::FromMoments(10, mean, m2)}).ok());
  const std::string before = server.Save();
  mean[2] = 1e308;  // finite: it passed the finiteness checks and left Inf in the merge
  absl::StatusOr<align::RewardStats> r =
      server.MergeStats({*align::RewardStats::FromMoments(10, mean, m2)});
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("clients[0].mean: entry 2"));
  EXPECT_EQ(server.Save(), before);
  // The server restores its own checkpoint (it used to refuse it after the Inf).
  EXPECT_TRUE(server.Restore(server.Save()).ok());
  m2[0] = 1e300;
  mean[2] = 0.5;
  r = server.MergeStats({*align::RewardStats::FromMoments(10, mean, m2)});
  EXPECT_THAT(r.status().message(), HasSubstr("clients[0].m2"));
  EXPECT_EQ(server.Save(), before);
}

TEST(BoundsTest, ApplyRoundRefusesAHugeGradientAndComputeAdvantagesHugeRewards) {
  const RunConfig c = Smoke();
  GbsServer server = Server(c);
  const std::string before = server.Save();
  align::ClientUpdate u;
  u.client_id = 1;
  u.g = nn::Vector::Zero(server.actor().num_params());
  u.g[7] = -1e30;  // finite in float32 too (its squares are not), far beyond the 1e15 bound
  u.num_samples = 10;
  absl::StatusOr<RoundResult> r = server.ApplyRound({u});
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("updates[0].g (client 1): entry 7"));
  EXPECT_EQ(server.Save(), before);
  const int n = c.run.env.num_uavs;
  nn::Matrix states = nn::Matrix::Zero(server.options().state_dim, 3);
  std::vector<nn::Matrix> rewards(n, nn::Matrix::Zero(2, 5));
  rewards[3](1, 4) = 1e30;
  absl::StatusOr<AdvantageSummary> a = server.ComputeAdvantages(states, rewards, false);
  EXPECT_EQ(a.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(a.status().message(), HasSubstr("rewards[3]: entry"));
  rewards[3](1, 4) = 0;
  states(0, 0) = 1e30;
  a = server.ComputeAdvantages(states, rewards, false);
  EXPECT_THAT(a.status().message(), HasSubstr("states: entry 0"));
  EXPECT_EQ(server.Save(), before);
}

TEST(BoundsTest, EndTaskStoresAtMostOneAnchorPerTaskOfTheChain) {
  const RunConfig c = Smoke();
  GbsServer server = Server(c);
  EXPECT_EQ(server.options().max_tasks, 3);
  align::ClientUpdate u;
  u.client_id = 0;
  u.g = nn::Vector::Constant(server.actor().num_params(), 1e-3);
  u.num_samples = 10;
  for (int task = 0; task < 3; ++task) {
    ASSERT_TRUE(server.ApplyRound({u}).ok());
    ASSERT_TRUE(server.EndTask("t" + std::to_string(task)).ok());
  }
  ASSERT_TRUE(server.ApplyRound({u}).ok());
  const std::string before = server.Save();
  absl::StatusOr<TaskEndSummary> end = server.EndTask("one_more");
  EXPECT_EQ(end.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(end.status().message(), HasSubstr("max_tasks"));
  EXPECT_EQ(server.Save(), before);
}

TEST(BoundsTest, AnAgentRefusesAHugeActorAndAnIntervalBeyondItsCap) {
  const RunConfig c = Smoke();
  const MethodSpec method = *FindMethod("scfl");
  GbsServer server = Server(c);
  absl::StatusOr<UavAgent> agent = UavAgent::Create(0, c.run, method, server.actor_params());
  ASSERT_TRUE(agent.ok());
  nn::Vector huge = server.actor_params();
  huge[3] = 1e30;  // finite (in float32 too); Act then returned NaN log-probabilities
  absl::Status s = agent->SetActor(huge);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("actor_params: entry 3"));
  EXPECT_EQ(UavAgent::Create(1, c.run, method, huge).status().code(),
            absl::StatusCode::kInvalidArgument);
  // The interval buffer holds at most training.interval transitions.
  const nn::Vector obs = nn::Vector::Constant(agent->obs_dim(), 0.1);
  const nn::Vector reward = nn::Vector::Constant(5, 0.2);
  ASSERT_TRUE(agent->Step(nullptr, false, &obs, false).ok());
  for (int t = 0; t < c.run.interval; ++t) {
    ASSERT_TRUE(agent->Step(&reward, false, &obs, false).ok()) << t;
  }
  EXPECT_EQ(agent->num_steps(), c.run.interval);
  const int64_t actions = agent->actions();
  absl::StatusOr<std::optional<Action>> over = agent->Step(&reward, false, &obs, false);
  EXPECT_EQ(over.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(over.status().message(), HasSubstr("training.interval"));
  EXPECT_EQ(agent->num_steps(), c.run.interval);
  EXPECT_EQ(agent->actions(), actions);
  // Huge advantages are refused too, naming the field.
  absl::StatusOr<int> b = agent->SetAdvantages(nn::Matrix::Constant(c.run.interval, 5, 1e30),
                                               rl::RoundSchedule{}, 4);
  EXPECT_THAT(b.status().message(), HasSubstr("advantages: entry 0"));
}

TEST(BoundsTest, ScenarioRefusesUnrepresentableAndHugeNumbersAndTooManyUsers) {
  absl::StatusOr<env::Deployment> d =
      ParseScenario(R"({"environment": "urban", "uavs": [[600, 1000, 1e999]], "users": [[1, 1]]})");
  EXPECT_EQ(d.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(d.status().message(), HasSubstr("number overflow"));
  d = ParseScenario(
      R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[1, 1]], "uav_speeds_mps": [1e300]})");
  EXPECT_THAT(d.status().message(), HasSubstr("uav_speeds_mps[0]"));
  std::string many = R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [)";
  for (int u = 0; u <= kMaxScenarioUsers; ++u) many += (u ? ",[1,1]" : "[1,1]");
  d = ParseScenario(many + "]}");
  EXPECT_THAT(d.status().message(), HasSubstr("users: 20001 users, more than the 20000"));
}

// The largest legal scenario, every number written with 17 significant digits, is well inside
// kMaxScenarioBytes and accepted; a text one byte longer than the bound (a small scenario padded
// with whitespace, valid JSON) is refused before it is parsed, naming its size.
TEST(BoundsTest, ScenarioTextLongerThanTheBoundIsRefusedBeforeParsing) {
  std::string largest = R"({"environment": "urban", "uavs": [)";
  for (int i = 0; i < kMaxScenarioUavs; ++i) {
    largest += absl::StrCat(i ? ", " : "", "[", 10.123456789012345 + i, ", 1000.1234567890123, 100.12345678901234]");
  }
  largest += R"(], "uav_speeds_mps": [)";
  for (int i = 0; i < kMaxScenarioUavs; ++i) largest += (i ? ", 10.123456789012345" : "10.123456789012345");
  largest += R"(], "users": [)";
  for (int u = 0; u < kMaxScenarioUsers; ++u) {
    largest += (u ? ", [1234.5678901234567, 1234.5678901234567]" : "[1234.5678901234567, 1234.5678901234567]");
  }
  largest += R"(], "shadowing_db": [)";
  for (int u = 0; u < kMaxScenarioUsers; ++u) largest += (u ? ", -12.345678901234567" : "-12.345678901234567");
  largest += "]}";
  EXPECT_LT(largest.size(), kMaxScenarioBytes / 2);
  absl::StatusOr<env::Deployment> d = ParseScenario(largest);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->users.size(), static_cast<size_t>(kMaxScenarioUsers));
  std::string padded = R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[1, 1]]})";
  ASSERT_TRUE(ParseScenario(padded).ok());
  padded.resize(kMaxScenarioBytes + 1, ' ');
  d = ParseScenario(padded);
  EXPECT_EQ(d.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(d.status().message(),
              HasSubstr(absl::StrCat("scenario: ", kMaxScenarioBytes + 1, " bytes, more than the ",
                                     kMaxScenarioBytes)));
}

}  // namespace
}  // namespace scfl::experiment
