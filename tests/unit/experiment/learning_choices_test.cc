// The choices that change learning (SPEC 8; docs/training.md "Learning choices"): the training.*
// keys normalize_advantages, gdpo_memory, gdpo_ema_decay, schedule_horizon, clip_floor and
// entropy_floor parse strictly, name the key in every error and round-trip through ToYaml; they
// reach the GbsServer, the UpdateOptions and the schedule (ScheduleAt) every mode's loop
// share; the schedule and the GDPO memories match hand computations; normalize_advantages false
// gives the un-normalised surrogate gradient.
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/align/gdpo.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/embedded.h"
#include "core/experiment/run_options.h"
#include "core/experiment/uav_learner.h"
#include "core/rl/ppo.h"
#include "core/rl/schedules.h"
#include "gmock/gmock.h"
#include "tests/unit/experiment/config_test_util.h"
#include "gtest/gtest.h"
#include "tests/unit/tolerance.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

// The error of the default config with `overrides` ("" when it parsed).
std::string ErrorOf(const std::vector<std::string>& overrides) {
  return scfl::testing::ConfigErrorOf("", overrides);
}

using scfl::testing::ParseOrDie;

// ---------------------------------------------------------------------------------------------
// Config

TEST(LearningChoicesConfigTest, DefaultsAreTheFirstBuildsBehaviour) {
  const RunOptions o = ParseOrDie("").run;
  EXPECT_TRUE(o.normalize_advantages);
  EXPECT_EQ(o.gdpo_memory, GdpoMemory::kRunning);
  EXPECT_EQ(o.gdpo_ema_decay, 0.9);
  EXPECT_EQ(o.schedule_horizon, rl::ScheduleHorizon::kRun);
  EXPECT_EQ(o.clip_floor, 0.0);
  EXPECT_EQ(o.entropy_floor, 0.0);
  const std::string yaml = ToYaml(RunConfig{});
  EXPECT_THAT(yaml, HasSubstr("normalize_advantages: true\n"));
  EXPECT_THAT(yaml, HasSubstr("gdpo_memory: running\n"));
  EXPECT_THAT(yaml, HasSubstr("gdpo_ema_decay: 0.9\n"));
  EXPECT_THAT(yaml, HasSubstr("schedule_horizon: run\n"));
  EXPECT_THAT(yaml, HasSubstr("clip_floor: 0\n"));
  EXPECT_THAT(yaml, HasSubstr("entropy_floor: 0\n"));
}

TEST(LearningChoicesConfigTest, KeysParseAndRoundTrip) {
  const RunConfig c = ParseOrDie(R"(
training:
  normalize_advantages: false
  gdpo_memory: ema
  gdpo_ema_decay: 0.7000000000000001
  schedule_horizon: task
  clip_floor: 0.05
  entropy_floor: 0.001
)");
  const RunOptions& o = c.run;
  EXPECT_FALSE(o.normalize_advantages);
  EXPECT_EQ(o.gdpo_memory, GdpoMemory::kEma);
  EXPECT_EQ(o.gdpo_ema_decay, 0.7000000000000001);
  EXPECT_EQ(o.schedule_horizon, rl::ScheduleHorizon::kTask);
  EXPECT_EQ(o.clip_floor, 0.05);
  EXPECT_EQ(o.entropy_floor, 0.001);
  const std::string yaml = ToYaml(c);
  EXPECT_THAT(yaml, HasSubstr("normalize_advantages: false\n"));
  EXPECT_THAT(yaml, HasSubstr("gdpo_memory: ema\n"));
  EXPECT_THAT(yaml, HasSubstr("schedule_horizon: task\n"));
  const RunConfig back = ParseOrDie(yaml);
  EXPECT_EQ(ToYaml(back), yaml);
  EXPECT_FALSE(back.run.normalize_advantages);
  EXPECT_EQ(back.run.gdpo_memory, GdpoMemory::kEma);
  EXPECT_EQ(back.run.gdpo_ema_decay, 0.7000000000000001);
  EXPECT_EQ(back.run.schedule_horizon, rl::ScheduleHorizon::kTask);
  EXPECT_EQ(back.run.clip_floor, 0.05);
  EXPECT_EQ(back.run.entropy_floor, 0.001);
  // per_task and the boundaries of the ranges are accepted; overrides work like the file.
  const RunOptions p = ParseOrDie("", {"training.gdpo_memory=per_task",
                                           "training.gdpo_ema_decay=1", "training.clip_floor=0.2",
                                           "training.normalize_advantages=true"})
                               .run;
  EXPECT_EQ(p.gdpo_memory, GdpoMemory::kPerTask);
  EXPECT_EQ(p.gdpo_ema_decay, 1.0);
  EXPECT_EQ(p.clip_floor, 0.2);
  EXPECT_TRUE(p.normalize_advantages);
  EXPECT_THAT(ToYaml(ParseOrDie("", {"training.gdpo_memory=per_task"})),
              HasSubstr("gdpo_memory: per_task\n"));
}

TEST(LearningChoicesConfigTest, BadValuesNameTheKey) {
  EXPECT_THAT(ErrorOf({"training.normalize_advantages=yes"}),
              StartsWith("training.normalize_advantages: expected true or false, got yes"));
  EXPECT_THAT(ErrorOf({"training.normalize_advantages=1"}),
              StartsWith("training.normalize_advantages: expected true or false"));
  EXPECT_THAT(ErrorOf({"training.normalize_advantages='true'"}),
              StartsWith("training.normalize_advantages: expected true or false"));
  EXPECT_THAT(ErrorOf({"training.normalize_advantages=[true]"}),
              StartsWith("training.normalize_advantages: expected true or false, got a list"));
  EXPECT_THAT(ErrorOf({"training.gdpo_memory=forever"}),
              StartsWith("training.gdpo_memory: unknown GDPO memory \"forever\" (expected "
                         "running, per_task or ema)"));
  EXPECT_THAT(ErrorOf({"training.gdpo_memory=[ema]"}), StartsWith("training.gdpo_memory: "));
  EXPECT_THAT(ErrorOf({"training.gdpo_ema_decay=0"}),
              StartsWith("training.gdpo_ema_decay: must be in (0, 1] (got 0)"));
  EXPECT_THAT(ErrorOf({"training.gdpo_ema_decay=1.5"}),
              StartsWith("training.gdpo_ema_decay: must be in (0, 1] (got 1.5)"));
  EXPECT_THAT(ErrorOf({"training.gdpo_ema_decay=fast"}),
              StartsWith("training.gdpo_ema_decay: expected a number"));
  EXPECT_THAT(ErrorOf({"training.schedule_horizon=episode"}),
              StartsWith("training.schedule_horizon: unknown schedule horizon \"episode\" "
                         "(expected run or task)"));
  EXPECT_THAT(ErrorOf({"training.clip_floor=0.3"}),
              StartsWith("training.clip_floor: must be in [0, 0.2] (got 0.3)"));
  EXPECT_THAT(ErrorOf({"training.clip_floor=-0.01"}),
              StartsWith("training.clip_floor: must be in [0, 0.2] (got -0.01)"));
  EXPECT_THAT(ErrorOf({"training.entropy_floor=-1"}),
              StartsWith("training.entropy_floor: must be >= 0 (got -1)"));
  EXPECT_THAT(ErrorOf({"training.entropy_floor=inf"}),
              StartsWith("training.entropy_floor: must be finite"));
  EXPECT_THAT(ErrorOf({"training.normalise_advantages=true"}),
              StartsWith("training.normalise_advantages: unknown key"));
}

TEST(LearningChoicesConfigTest, TheValidatorsRefuseThemToo) {
  RunOptions o = ParseOrDie("").run;
  o.gdpo_ema_decay = 0;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("gdpo_ema_decay"));
  o = ParseOrDie("").run;
  o.clip_floor = 0.25;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("clip_floor"));
  o = ParseOrDie("").run;
  o.entropy_floor = NAN;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("entropy_floor"));
  GbsServerOptions so;
  so.obs_dim = so.state_dim = 3;
  so.gdpo_ema_decay = 1.01;
  EXPECT_THAT(std::string(Validate(so).message()), HasSubstr("gdpo_ema_decay"));
}

// The memory choice and the critic's epochs / minibatch reach the server every mode builds
// (ServerOptionsOf: the embedded run, the FederationService and InitialGlobalActor all use it).
TEST(LearningChoicesConfigTest, ChoicesReachTheGbsServerAndTheUpdateOptions) {
  const RunConfig c = ParseOrDie("", {"training.gdpo_memory=ema", "training.gdpo_ema_decay=0.5",
                                      "training.critic_epochs=3", "training.critic_minibatch=17",
                                      "training.normalize_advantages=false", "env.horizon=5",
                                      "chain=[{preset: urban, episodes: 1, users: {num_users: 8}}]"});
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> t = EmbeddedRun::Create(c.run, *FindMethod("scfl"));
  ASSERT_TRUE(t.ok()) << t.status();
  const GbsServer* server = (*t)->server();
  ASSERT_NE(server, nullptr);
  EXPECT_EQ(server->options().gdpo_memory, GdpoMemory::kEma);
  EXPECT_EQ(server->options().gdpo_ema_decay, 0.5);
  EXPECT_EQ(server->options().critic_epochs, 3);
  EXPECT_EQ(server->options().critic_minibatch, 17);
  const UpdateOptions uo =
      UpdateOptionsOf(c.run, rl::RoundSchedule{.clip_epsilon = 0.1, .entropy_coef = 0.02});
  EXPECT_FALSE(uo.normalize_advantages);
  EXPECT_EQ(uo.clip_epsilon, 0.1);
  EXPECT_EQ(uo.entropy_coef, 0.02);
  EXPECT_EQ(uo.weights, nn::Vector(c.run.env.reward.weights.cast<nn::Scalar>()));
  EXPECT_TRUE(UpdateOptionsOf(ParseOrDie("").run, {}).normalize_advantages);
}

// ---------------------------------------------------------------------------------------------
// The schedule

// A chain of 3 phases of 2, 4 and 1 episodes, horizon 10: 70 steps.
RunOptions ScheduleChain() {
  RunOptions o = ParseOrDie("", {"env.horizon=10",
                                     "chain=[{preset: urban, episodes: 2}, {preset: suburban, "
                                     "episodes: 4}, {preset: rural, episodes: 1}]"})
                         .run;
  return o;
}

TEST(ScheduleAtTest, RunHorizonIsTheFirstBuildsSchedule) {
  const RunOptions o = ScheduleChain();
  // Episode 3 (phase 1, second episode), 35 of 70 steps done.
  rl::RoundSchedule s = ScheduleAt(o, 3, 35);
  EXPECT_EQ(s.clip_epsilon, rl::ClipEpsilon(35.0 / 70.0));  // bit for bit the old expression
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.1);
  EXPECT_EQ(s.entropy_coef, rl::EntropyCoefficient(3));
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.05 * 0.99 * 0.99 * 0.99);
  // The end of the chain: clip 0.
  s = ScheduleAt(o, 6, 70);
  EXPECT_EQ(s.clip_epsilon, 0.0);
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.05 * std::pow(0.99, 6));
  // The start.
  s = ScheduleAt(o, 0, 0);
  EXPECT_EQ(s.clip_epsilon, 0.2);
  EXPECT_EQ(s.entropy_coef, 0.05);
}

TEST(ScheduleAtTest, TaskHorizonRestartsAtEveryPhase) {
  RunOptions o = ScheduleChain();
  o.schedule_horizon = rl::ScheduleHorizon::kTask;
  // Episode 3 = phase 1 (episodes 2..5, steps 20..60), its second episode; 35 steps over the
  // chain = 15 of the phase's 40: clip 0.2 (1 - 15/40) = 0.125, entropy 0.05 x 0.99^1.
  rl::RoundSchedule s = ScheduleAt(o, 3, 35);
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.125);
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.0495);
  // The last step of phase 0 (episode 1, 20 steps): its clip reaches 0 ...
  s = ScheduleAt(o, 1, 20);
  EXPECT_EQ(s.clip_epsilon, 0.0);
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.0495);
  // ... and phase 1's first interval starts again near 0.2 (5 of 40 steps): 0.175, entropy 0.05.
  s = ScheduleAt(o, 2, 25);
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.175);
  EXPECT_EQ(s.entropy_coef, 0.05);
  // The one-episode last phase (steps 60..70): 5 steps in -> 0.1, episode-in-phase 0.
  s = ScheduleAt(o, 6, 65);
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.1);
  EXPECT_EQ(s.entropy_coef, 0.05);
  // In the first phase the two horizons differ only by the progress denominator.
  s = ScheduleAt(o, 0, 10);
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.2 * (1 - 10.0 / 20.0));
  o.schedule_horizon = rl::ScheduleHorizon::kRun;
  EXPECT_DOUBLE_EQ(ScheduleAt(o, 0, 10).clip_epsilon, 0.2 * (1 - 10.0 / 70.0));
}

TEST(ScheduleAtTest, FloorsBoundBothSchedulesFromBelow) {
  RunOptions o = ScheduleChain();
  o.clip_floor = 0.05;
  o.entropy_floor = 0.04;
  // Above the floors nothing changes: 35/70 -> 0.1; 0.05 x 0.99^3 = 0.0485... > 0.04.
  rl::RoundSchedule s = ScheduleAt(o, 3, 35);
  EXPECT_DOUBLE_EQ(s.clip_epsilon, 0.1);
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.05 * std::pow(0.99, 3));
  // 63 of 70 steps: annealed 0.02 < 0.05; episode 6: 0.05 x 0.99^6 = 0.04706 > 0.04.
  s = ScheduleAt(o, 6, 63);
  EXPECT_EQ(s.clip_epsilon, 0.05);
  EXPECT_DOUBLE_EQ(s.entropy_coef, 0.05 * std::pow(0.99, 6));
  o.entropy_floor = 0.048;  // 0.05 x 0.99^6 = 0.04706 < 0.048
  s = ScheduleAt(o, 6, 70);
  EXPECT_EQ(s.clip_epsilon, 0.05);
  EXPECT_EQ(s.entropy_coef, 0.048);
  // With the task horizon the floor holds at every phase end.
  o.schedule_horizon = rl::ScheduleHorizon::kTask;
  EXPECT_EQ(ScheduleAt(o, 1, 20).clip_epsilon, 0.05);
  EXPECT_DOUBLE_EQ(ScheduleAt(o, 2, 21).clip_epsilon, 0.2 * (1 - 1.0 / 40.0));
  // rl::Anneal with zero floors is the bare schedule.
  EXPECT_EQ(rl::Anneal({}, 0.3, 7).clip_epsilon, rl::ClipEpsilon(0.3));
  EXPECT_EQ(rl::Anneal({}, 0.3, 7).entropy_coef, rl::EntropyCoefficient(7));
}

// ---------------------------------------------------------------------------------------------
// The GDPO memory at the GBS

GbsServerOptions SmallServer(GdpoMemory memory, double beta = 0.9) {
  GbsServerOptions o;
  o.num_agents = 2;
  o.obs_dim = 4;
  o.state_dim = 3;
  o.num_objectives = 2;
  o.actor_hidden = {8};
  o.critic_hidden = {8};
  o.gdpo_memory = memory;
  o.gdpo_ema_decay = beta;
  return o;
}

align::RewardStats StatsOf(const Eigen::MatrixXd& rows) {
  align::RewardStats s(static_cast<int>(rows.cols()));
  EXPECT_TRUE(s.Update(rows).ok());
  return s;
}

Eigen::MatrixXd Rows(std::initializer_list<std::initializer_list<double>> rows) {
  Eigen::MatrixXd m(rows.size(), rows.begin()->size());
  int r = 0;
  for (const auto& row : rows) {
    int c = 0;
    for (double v : row) m(r, c++) = v;
    ++r;
  }
  return m;
}

TEST(GdpoMemoryTest, RunningMergesEverythingAndSurvivesTaskEnds) {
  absl::StatusOr<GbsServer> s = GbsServer::Create(SmallServer(GdpoMemory::kRunning),
                                                  *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_TRUE(s->MergeStats({StatsOf(Rows({{1, 0}, {3, 0}}))}).ok());
  ASSERT_TRUE(s->EndTask("a").ok());
  absl::StatusOr<align::RewardStats> g = s->MergeStats({StatsOf(Rows({{5, 2}, {7, 2}}))});
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->count(), 4);
  EXPECT_DOUBLE_EQ(g->Mean()[0], 4.0);   // (1 + 3 + 5 + 7) / 4
  EXPECT_DOUBLE_EQ(g->M2()[0], 20.0);    // 9 + 1 + 1 + 9
  EXPECT_DOUBLE_EQ(g->Mean()[1], 1.0);
}

TEST(GdpoMemoryTest, PerTaskResetsTheStatisticsAtEveryTaskEnd) {
  absl::StatusOr<GbsServer> s = GbsServer::Create(SmallServer(GdpoMemory::kPerTask),
                                                  *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(s.ok()) << s.status();
  absl::StatusOr<align::RewardStats> g =
      s->MergeStats({StatsOf(Rows({{1, 0}})), StatsOf(Rows({{3, 0}}))});
  ASSERT_TRUE(g.ok());
  g = s->MergeStats({StatsOf(Rows({{2, 4}}))});  // within a task: merged as running
  EXPECT_EQ(g->count(), 3);
  EXPECT_DOUBLE_EQ(g->Mean()[0], 2.0);
  ASSERT_TRUE(s->EndTask("a").ok());
  EXPECT_EQ(s->global_stats().count(), 0);
  EXPECT_EQ(s->global_stats().num_objectives(), 2);
  // The next task is normalised by its own rewards only.
  g = s->MergeStats({StatsOf(Rows({{5, 2}, {7, 2}}))});
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->count(), 2);
  EXPECT_DOUBLE_EQ(g->Mean()[0], 6.0);
  EXPECT_DOUBLE_EQ(g->M2()[0], 2.0);
  EXPECT_DOUBLE_EQ(g->Std()[0], 1.0);
  // The reset survives a checkpoint and a refused EndTask changes nothing.
  const std::string before = s->Save();
  EXPECT_FALSE(s->EndTask("").ok());
  EXPECT_EQ(s->Save(), before);
  absl::StatusOr<GbsServer> r = GbsServer::Create(SmallServer(GdpoMemory::kPerTask),
                                                  *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(r->Restore(before).ok());
  EXPECT_EQ(r->global_stats().count(), 2);
}

TEST(GdpoMemoryTest, EmaDownWeightsOldIntervalsByBetaPerMerge) {
  const double beta = 0.5;
  absl::StatusOr<GbsServer> s = GbsServer::Create(SmallServer(GdpoMemory::kEma, beta),
                                                  *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(s.ok()) << s.status();
  // Interval 1: rewards 0 and 2 (objective 0), 1 and 1 (objective 1).
  absl::StatusOr<align::RewardStats> g =
      s->MergeStats({StatsOf(Rows({{0, 1}})), StatsOf(Rows({{2, 1}}))});
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->count(), 2);  // nothing to decay yet
  EXPECT_DOUBLE_EQ(g->Mean()[0], 1.0);
  // Interval 2: rewards 4 and 6 (objective 0), 3 and 3 (objective 1). By hand: weights 0.5 for
  // the two old samples, 1 for the new: W = 3, mean_0 = (0.5 (0 + 2) + 4 + 6) / 3 = 11/3,
  // M2_0 = 0.5 ((0 - 11/3)^2 + (2 - 11/3)^2) + (4 - 11/3)^2 + (6 - 11/3)^2 = 41/3 (=13.667),
  // mean_1 = (0.5 (1 + 1) + 3 + 3) / 3 = 7/3, M2_1 = 0.5 (2 (4/3)^2) + 2 (2/3)^2 = 8/3.
  g = s->MergeStats({StatsOf(Rows({{4, 3}})), StatsOf(Rows({{6, 3}}))});
  ASSERT_TRUE(g.ok());
  EXPECT_DOUBLE_EQ(g->count(), 3.0);
  EXPECT_DOUBLE_EQ(g->Mean()[0], 11.0 / 3.0);
  EXPECT_NEAR(g->M2()[0], 41.0 / 3.0, 1e-12);
  EXPECT_DOUBLE_EQ(g->Mean()[1], 7.0 / 3.0);
  EXPECT_NEAR(g->M2()[1], 8.0 / 3.0, 1e-12);
  EXPECT_NEAR(g->Std()[0], std::sqrt(41.0 / 9.0), 1e-12);  // weighted population std
  // Interval 3: one reward 10 / 0. Weights 0.25, 0.25, 0.5, 0.5, 1: W = 2.5.
  g = s->MergeStats({StatsOf(Rows({{10, 0}}))});
  ASSERT_TRUE(g.ok());
  EXPECT_DOUBLE_EQ(g->count(), 2.5);
  EXPECT_FALSE(g->whole_count());
  const double w[] = {0.25, 0.25, 0.5, 0.5, 1}, r0[] = {0, 2, 4, 6, 10};
  double mean = 0, m2 = 0;
  for (int i = 0; i < 5; ++i) mean += w[i] * r0[i] / 2.5;
  for (int i = 0; i < 5; ++i) m2 += w[i] * (r0[i] - mean) * (r0[i] - mean);
  EXPECT_NEAR(g->Mean()[0], mean, 1e-12);  // 5.5
  EXPECT_NEAR(g->M2()[0], m2, 1e-12);
  // The fractional count survives the checkpoint bit for bit.
  absl::StatusOr<GbsServer> r = GbsServer::Create(SmallServer(GdpoMemory::kEma, beta),
                                                  *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(r->Restore(s->Save()).ok());
  EXPECT_EQ(r->global_stats().count(), 2.5);
  EXPECT_EQ(r->global_stats().M2(), s->global_stats().M2());
  EXPECT_EQ(r->Save(), s->Save());
  // ema survives task ends (unlike per_task).
  ASSERT_TRUE(s->EndTask("a").ok());
  EXPECT_EQ(s->global_stats().count(), 2.5);
}

TEST(GdpoMemoryTest, EmaWithBetaOneIsRunningBitForBit) {
  absl::StatusOr<GbsServer> ema = GbsServer::Create(SmallServer(GdpoMemory::kEma, 1.0),
                                                    *FindMethod("scfl_no_temporal"));
  absl::StatusOr<GbsServer> run = GbsServer::Create(SmallServer(GdpoMemory::kRunning),
                                                    *FindMethod("scfl_no_temporal"));
  ASSERT_TRUE(ema.ok() && run.ok());
  for (int k = 0; k < 3; ++k) {
    const std::vector<align::RewardStats> c = {StatsOf(Rows({{0.1 * k, 1.0 / 3}, {k * 1.7, 2}})),
                                               StatsOf(Rows({{-0.3, k * 0.9}}))};
    ASSERT_TRUE(ema->MergeStats(c).ok());
    ASSERT_TRUE(run->MergeStats(c).ok());
  }
  EXPECT_EQ(ema->global_stats().count(), 9);
  EXPECT_EQ(ema->global_stats().Mean(), run->global_stats().Mean());
  EXPECT_EQ(ema->global_stats().M2(), run->global_stats().M2());
}

TEST(RewardStatsWeightTest, DecayAndTheWeightedRecord) {
  align::RewardStats s = StatsOf(Rows({{1, 2}, {3, 2}}));
  EXPECT_TRUE(s.whole_count());
  EXPECT_FALSE(s.Decay(0).ok());
  EXPECT_FALSE(s.Decay(1.5).ok());
  EXPECT_EQ(s.count(), 2);
  ASSERT_TRUE(s.Decay(1).ok());
  EXPECT_EQ(s.count(), 2);
  // A whole count writes the v1 record (an int64 count), as before fractional counts existed.
  std::string v1;
  s.AppendTo(&v1);
  EXPECT_THAT(v1, HasSubstr("scfl.align.RewardStats.v1"));
  ASSERT_TRUE(s.Decay(0.75).ok());
  EXPECT_EQ(s.count(), 1.5);
  EXPECT_EQ(s.M2()[0], 1.5);  // 2 x 0.75
  EXPECT_EQ(s.Mean()[0], 2.0);
  std::string v2;
  s.AppendTo(&v2);
  EXPECT_THAT(v2, HasSubstr("scfl.align.RewardStats.v2"));
  std::string_view in = v2;
  absl::StatusOr<align::RewardStats> back = align::RewardStats::Parse(&in);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(in.empty());
  EXPECT_EQ(back->count(), 1.5);
  EXPECT_EQ(back->M2(), s.M2());
  std::string_view in1 = v1;
  EXPECT_EQ(align::RewardStats::Parse(&in1)->count(), 2);
  EXPECT_FALSE(align::RewardStats::FromMoments(-0.5, Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(2)).ok());
  EXPECT_FALSE(
      align::RewardStats::FromMoments(INFINITY, Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(2)).ok());
}

// ---------------------------------------------------------------------------------------------
// normalize_advantages

TEST(NormalizeAdvantagesTest, FalseGivesTheRawSurrogateGradient) {
  // One objective with a constant advantage A = 2 on every sample (non-zero mean): normalised,
  // A becomes 0 (minus its mean, over its std + eps) and the surrogate gradient vanishes;
  // un-normalised, at ratio 1 the gradient of -w mean_b(ratio_b A) is -w A mean_b grad log pi(a_b)
  // (no clipping at the start), i.e. 2 x the gradient of the same loss with A = 1.
  UavLearnerOptions lo;
  lo.obs_dim = 3;
  lo.num_actions = 4;
  lo.num_objectives = 1;
  lo.actor_hidden = {5};
  const MethodSpec method = *FindMethod("scfl");
  GbsServerOptions so;
  so.obs_dim = 3;
  so.state_dim = 2;
  so.num_actions = 4;
  so.num_objectives = 1;
  so.actor_hidden = {5};
  absl::StatusOr<GbsServer> server = GbsServer::Create(so, method);
  ASSERT_TRUE(server.ok()) << server.status();
  absl::StatusOr<UavLearner> l = UavLearner::Create(0, lo, method, server->actor_params());
  ASSERT_TRUE(l.ok()) << l.status();
  Rng rng(4);
  for (int t = 0; t < 12; ++t) {
    nn::Vector obs(3);
    for (int j = 0; j < 3; ++j) obs[j] = rng.Normal();
    absl::StatusOr<Action> a = l->Act(obs, false, rng);
    ASSERT_TRUE(a.ok());
    ASSERT_TRUE(l->Store(obs, a->action, a->log_prob, nn::Vector::Constant(1, 0.5)).ok());
  }
  UpdateOptions o;
  o.weights = nn::Vector::Constant(1, 1.0);
  o.entropy_coef = 0;
  const nn::Matrix two = nn::Matrix::Constant(12, 1, 2.0);
  const nn::Matrix one = nn::Matrix::Constant(12, 1, 1.0);
  Rng r(1);
  o.normalize_advantages = true;
  absl::StatusOr<LearnerUpdate> normalised = l->ComputeUpdate(two, {}, o, r);
  o.normalize_advantages = false;
  absl::StatusOr<LearnerUpdate> raw2 = l->ComputeUpdate(two, {}, o, r);
  absl::StatusOr<LearnerUpdate> raw1 = l->ComputeUpdate(one, {}, o, r);
  ASSERT_TRUE(normalised.ok() && raw2.ok() && raw1.ok());
  EXPECT_LT(normalised->upload.g.norm(), 1e-12);
  EXPECT_GT(raw1->upload.g.norm(), 1e-6);
  EXPECT_LT((raw2->upload.g - 2.0 * raw1->upload.g).norm(), 1e-12 * raw2->upload.g.norm());
  // And by hand: -A mean_b d log pi(a_b | o_b) / d theta, from the actor's own log-prob gradient.
  rl::PpoOptions ppo;
  ppo.entropy_coef = 0;
  ppo.normalize_advantages = false;
  std::vector<int> all(12);
  for (int t = 0; t < 12; ++t) all[t] = t;
  absl::StatusOr<rl::PpoMinibatch> mb = l->buffer().Minibatch(all, two);
  ASSERT_TRUE(mb.ok());
  absl::StatusOr<rl::PpoGradients> g =
      rl::ObjectiveWiseGradients(l->actor(), *mb, nn::Vector::Constant(1, 1.0), ppo);
  ASSERT_TRUE(g.ok());
  // float32: the learner's Gram path and the explicit gradient sum the same terms in another
  // order (~10 roundings, eps 6e-8), so 2e-6 relative; 1e-12 with double networks.
  EXPECT_LT((raw2->upload.g - g->objective_grads.col(0)).norm(),
            testing::Tol(1e-12, 2e-6) * raw2->upload.g.norm());
}

}  // namespace
}  // namespace scfl::experiment
