// The standard PPO recipe's learning choices (SPEC 8; docs/training.md "Learning choices"):
// training.normalize_observations, obs_clip, normalize_values, actor_max_grad_norm and
// critic_max_grad_norm.
//   - Config: the keys parse, round-trip through ToYaml, reach the GbsServer and are refused
//     naming the key.
//   - GbsServer: the observation moments merge by parallel Welford (== the moments of every row at
//     once) and are refused when off / of the wrong size / huge, nothing applied; MergeInterval is
//     all or nothing; ValueNorm's statistics are the moments of the GAE returns and the next
//     interval's values are de-standardised with them; the checkpoint round-trips both statistics
//     bit for bit and refuses the other setting naming the key; the clipped actor step is Adam's
//     step of the gradient scaled to the max norm; the critic's clip has an effect.
//   - UavAgent: reports the moments of the RAW observations, acts on and stores the normalised
//     ones, keeps the normaliser through SaveState / RestoreState and refuses the other setting.
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/align/gdpo.h"
#include "core/common/random.h"
#include "core/env/rewards.h"
#include "core/experiment/agent.h"
#include "core/experiment/config.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/obs_norm.h"
#include "core/experiment/run_options.h"
#include "core/nn/adam.h"
#include "core/nn/value_loss.h"
#include "core/rl/gae.h"
#include "gmock/gmock.h"
#include "tests/unit/experiment/config_test_util.h"
#include "gtest/gtest.h"
#include "tests/unit/tolerance.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

constexpr int kK = 5;

// |a - b| <= tol max(1, |b|) for every entry.
template <class A, class B>
::testing::AssertionResult AllNear(const A& a, const B& b, double tol) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    return ::testing::AssertionFailure() << "sizes differ";
  }
  for (Eigen::Index r = 0; r < a.rows(); ++r) {
    for (Eigen::Index c = 0; c < a.cols(); ++c) {
      const double x = static_cast<double>(a(r, c)), y = static_cast<double>(b(r, c));
      if (!(std::abs(x - y) <= tol * std::max(1.0, std::abs(y)))) {
        return ::testing::AssertionFailure() << "(" << r << ", " << c << "): " << x << " vs " << y;
      }
    }
  }
  return ::testing::AssertionSuccess();
}

void ExpectSameStats(const align::RewardStats& a, const align::RewardStats& b) {
  ASSERT_EQ(a.num_objectives(), b.num_objectives());
  EXPECT_EQ(a.count(), b.count());
  EXPECT_TRUE(a.Mean() == b.Mean());
  EXPECT_TRUE(a.M2() == b.M2());
}

// Welford merges against the one-pass statistics: equal to rounding (double arithmetic).
void ExpectStatsNear(const align::RewardStats& got, const align::RewardStats& want) {
  ASSERT_EQ(got.num_objectives(), want.num_objectives());
  EXPECT_EQ(got.count(), want.count());
  EXPECT_TRUE(AllNear(got.Mean(), want.Mean(), 1e-12));
  EXPECT_TRUE(AllNear(got.M2(), want.M2(), 1e-11));
}

Eigen::MatrixXd RandomRows(int rows, int cols, Rng& rng, double scale = 1.0, double shift = 0.0) {
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index j = 0; j < m.size(); ++j) m.data()[j] = scale * rng.Normal() + shift;
  return m;
}

align::RewardStats StatsOf(const Eigen::MatrixXd& rows) {
  align::RewardStats s(static_cast<int>(rows.cols()));
  EXPECT_TRUE(s.Update(rows).ok());
  return s;
}

// A small server: 2 agents, obs_dim = state_dim = 3, K = 5, tiny networks.
GbsServerOptions Small() {
  GbsServerOptions o;
  o.num_agents = 2;
  o.obs_dim = 3;
  o.state_dim = 3;
  o.num_objectives = kK;
  o.actor_hidden = {8};
  o.critic_hidden = {8};
  o.critic_epochs = 2;
  o.critic_minibatch = 4;
  o.seed = 5;
  // Every choice off (whatever the defaults); the tests turn on what they test.
  o.normalize_observations = false;
  o.normalize_values = false;
  o.actor_max_grad_norm = 0;
  o.critic_max_grad_norm = 0;
  return o;
}

GbsServer Make(const GbsServerOptions& o, const char* method = "scfl") {
  absl::StatusOr<GbsServer> s = GbsServer::Create(o, *FindMethod(method));
  EXPECT_TRUE(s.ok()) << s.status();
  return *std::move(s);
}

// The critic's input for agent i, as the server builds it (the state and a one-hot of the id).
nn::Matrix CriticInput(const nn::Matrix& states, int agent, int num_agents) {
  nn::Matrix x = nn::Matrix::Zero(states.rows() + num_agents, states.cols());
  x.topRows(states.rows()) = states;
  x.row(states.rows() + agent).setOnes();
  return x;
}

// An interval of T steps for o.num_agents agents: states state_dim x (T + 1), rewards T x K.
struct Interval {
  nn::Matrix states;
  std::vector<nn::Matrix> rewards;
};

Interval RandomInterval(const GbsServerOptions& o, int t_count, Rng& rng) {
  Interval in;
  in.states = RandomRows(o.state_dim, t_count + 1, rng).cast<nn::Scalar>();
  for (int i = 0; i < o.num_agents; ++i) {
    // Rewards of different scales and offsets per head, as the objectives have.
    Eigen::MatrixXd r = RandomRows(t_count, kK, rng);
    for (int k = 0; k < kK; ++k) r.col(k) = r.col(k) * (0.5 + k) + Eigen::VectorXd::Constant(t_count, 3.0 * k - 4.0);
    in.rewards.push_back(r.cast<nn::Scalar>());
  }
  return in;
}

// ---------------------------------------------------------------------------------------------
// Config

// The error of the default config with `overrides` ("" when it parsed).
std::string ErrorOf(const std::vector<std::string>& overrides) {
  return scfl::testing::ConfigErrorOf("", overrides);
}

using scfl::testing::ParseOrDie;

TEST(RecipeConfigTest, DefaultsAreTheServersAndWrittenOut) {
  // Whatever the defaults are, the config's are the GbsServer's and ToYaml writes them.
  const RunOptions o = ParseOrDie("").run;
  const GbsServerOptions d;
  EXPECT_EQ(o.normalize_observations, d.normalize_observations);
  EXPECT_EQ(o.obs_clip, d.obs_clip);
  EXPECT_EQ(o.normalize_values, d.normalize_values);
  EXPECT_EQ(o.actor_max_grad_norm, d.actor_max_grad_norm);
  EXPECT_EQ(o.critic_max_grad_norm, d.critic_max_grad_norm);
  EXPECT_EQ(o.env.reward.load_credit, env::RewardParams{}.load_credit);
  EXPECT_EQ(env::RewardParams{}.load_credit, env::LoadCredit::kShared);
  const std::string yaml = ToYaml(RunConfig{});
  auto tf = [](bool b) { return b ? "true\n" : "false\n"; };
  EXPECT_THAT(yaml, HasSubstr(absl::StrCat("normalize_observations: ", tf(d.normalize_observations))));
  EXPECT_THAT(yaml, HasSubstr(absl::StrCat("normalize_values: ", tf(d.normalize_values))));
  EXPECT_THAT(yaml, HasSubstr("obs_clip: "));
  EXPECT_THAT(yaml, HasSubstr("actor_max_grad_norm: "));
  EXPECT_THAT(yaml, HasSubstr("critic_max_grad_norm: "));
  EXPECT_THAT(yaml, HasSubstr("load_credit: shared"));
  const RunOptions back = ParseOrDie(yaml).run;
  EXPECT_EQ(back.normalize_observations, d.normalize_observations);
  EXPECT_EQ(back.obs_clip, d.obs_clip);
  EXPECT_EQ(back.normalize_values, d.normalize_values);
  EXPECT_EQ(back.actor_max_grad_norm, d.actor_max_grad_norm);
  EXPECT_EQ(back.critic_max_grad_norm, d.critic_max_grad_norm);
  // All off: the server options are off too (false / 0 = the first build).
  const GbsServerOptions so = ServerOptionsOf(
      ParseOrDie("", {"training.normalize_observations=false", "training.normalize_values=false",
                      "training.actor_max_grad_norm=0", "training.critic_max_grad_norm=0"})
          .run);
  EXPECT_FALSE(so.normalize_observations);
  EXPECT_FALSE(so.normalize_values);
  EXPECT_EQ(so.actor_max_grad_norm, 0.0);
  EXPECT_EQ(so.critic_max_grad_norm, 0.0);
  EXPECT_THAT(ToYaml(ParseOrDie("", {"training.normalize_observations=false"})),
              HasSubstr("normalize_observations: false\n"));
}

TEST(RecipeConfigTest, KeysParseRoundTripAndReachTheServer) {
  const RunConfig c = ParseOrDie(R"(
env:
  reward: {load_credit: difference}
training:
  normalize_observations: true
  obs_clip: 4.25
  normalize_values: true
  actor_max_grad_norm: 0.5
  critic_max_grad_norm: 0.30000000000000004
)");
  const RunOptions& o = c.run;
  EXPECT_TRUE(o.normalize_observations);
  EXPECT_EQ(o.obs_clip, 4.25);
  EXPECT_TRUE(o.normalize_values);
  EXPECT_EQ(o.actor_max_grad_norm, 0.5);
  EXPECT_EQ(o.critic_max_grad_norm, 0.30000000000000004);
  EXPECT_EQ(o.env.reward.load_credit, env::LoadCredit::kDifference);
  EXPECT_EQ(o.env.reward.scheme, env::RewardParams{}.scheme);  // the other reward keys: defaults
  const std::string yaml = ToYaml(c);
  EXPECT_THAT(yaml, HasSubstr("normalize_observations: true\n"));
  EXPECT_THAT(yaml, HasSubstr("obs_clip: 4.25\n"));
  EXPECT_THAT(yaml, HasSubstr("normalize_values: true\n"));
  EXPECT_THAT(yaml, HasSubstr("actor_max_grad_norm: 0.5\n"));
  EXPECT_THAT(yaml, HasSubstr("load_credit: difference"));
  const RunConfig back = ParseOrDie(yaml);
  EXPECT_EQ(ToYaml(back), yaml);
  EXPECT_TRUE(back.run.normalize_observations);
  EXPECT_EQ(back.run.obs_clip, 4.25);
  EXPECT_TRUE(back.run.normalize_values);
  EXPECT_EQ(back.run.actor_max_grad_norm, 0.5);
  EXPECT_EQ(back.run.critic_max_grad_norm, 0.30000000000000004);  // every bit
  EXPECT_EQ(back.run.env.reward.load_credit, env::LoadCredit::kDifference);

  const GbsServerOptions so = ServerOptionsOf(o);
  EXPECT_TRUE(so.normalize_observations);
  EXPECT_EQ(so.obs_clip, 4.25);
  EXPECT_TRUE(so.normalize_values);
  EXPECT_EQ(so.actor_max_grad_norm, 0.5);
  EXPECT_EQ(so.critic_max_grad_norm, 0.30000000000000004);

  // Overrides work like the file; shared and the range ends are accepted.
  const RunOptions p = ParseOrDie("", {"training.normalize_observations=false",
                                       "training.normalize_values=false",
                                       "training.obs_clip=1e-3", "training.actor_max_grad_norm=0",
                                       "env.reward.load_credit=shared"})
                           .run;
  EXPECT_FALSE(p.normalize_observations);
  EXPECT_FALSE(p.normalize_values);
  EXPECT_EQ(p.obs_clip, 1e-3);
  EXPECT_EQ(p.actor_max_grad_norm, 0.0);
  EXPECT_EQ(p.env.reward.load_credit, env::LoadCredit::kShared);
  EXPECT_EQ(ParseOrDie("", {"env.reward.load_credit=difference"}).run.env.reward.load_credit,
            env::LoadCredit::kDifference);
}

TEST(RecipeConfigTest, BadValuesNameTheKey) {
  EXPECT_THAT(ErrorOf({"training.normalize_observations=yes"}),
              StartsWith("training.normalize_observations: expected true or false, got yes"));
  EXPECT_THAT(ErrorOf({"training.normalize_values=1"}),
              StartsWith("training.normalize_values: expected true or false"));
  EXPECT_THAT(ErrorOf({"training.obs_clip=0"}), StartsWith("training.obs_clip: must be > 0 (got 0)"));
  EXPECT_THAT(ErrorOf({"training.obs_clip=-2"}),
              StartsWith("training.obs_clip: must be > 0 (got -2)"));
  EXPECT_THAT(ErrorOf({"training.obs_clip=inf"}), StartsWith("training.obs_clip: must be finite"));
  EXPECT_THAT(ErrorOf({"training.obs_clip=wide"}),
              StartsWith("training.obs_clip: expected a number"));
  EXPECT_THAT(ErrorOf({"training.actor_max_grad_norm=-0.5"}),
              StartsWith("training.actor_max_grad_norm: must be >= 0 (got -0.5)"));
  EXPECT_THAT(ErrorOf({"training.actor_max_grad_norm=nan"}),
              StartsWith("training.actor_max_grad_norm: "));
  EXPECT_THAT(ErrorOf({"training.critic_max_grad_norm=-1"}),
              StartsWith("training.critic_max_grad_norm: must be >= 0 (got -1)"));
  EXPECT_THAT(ErrorOf({"training.critic_max_grad_norm=[1]"}),
              StartsWith("training.critic_max_grad_norm: expected a number, got a list"));
  EXPECT_THAT(ErrorOf({"env.reward.load_credit=x"}),
              StartsWith("env.reward.load_credit: unknown load credit \"x\" (expected shared or "
                         "difference)"));
  EXPECT_THAT(ErrorOf({"env.reward.load_credit=[shared]"}),
              StartsWith("env.reward.load_credit: expected a load credit name, got a list"));
  EXPECT_THAT(ErrorOf({"training.normalise_observations=true"}),
              StartsWith("training.normalise_observations: unknown key"));

  // The validators of the options structs refuse them too, naming the field.
  RunOptions o = ParseOrDie("").run;
  o.obs_clip = 0;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("training.obs_clip"));
  o = ParseOrDie("").run;
  o.actor_max_grad_norm = -1;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("training.actor_max_grad_norm"));
  o = ParseOrDie("").run;
  o.critic_max_grad_norm = std::numeric_limits<double>::infinity();
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("training.critic_max_grad_norm"));
  const char* name[] = {"obs_clip", "actor_max_grad_norm", "critic_max_grad_norm"};
  for (int field = 0; field < 3; ++field) {
    GbsServerOptions so = Small();
    if (field == 0) so.obs_clip = 0;
    if (field == 1) so.actor_max_grad_norm = std::nan("");
    if (field == 2) so.critic_max_grad_norm = -1;
    const absl::Status s = Validate(so);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << name[field];
    EXPECT_THAT(std::string(s.message()), HasSubstr(absl::StrCat("GbsServerOptions.", name[field])));
    EXPECT_FALSE(GbsServer::Create(so, *FindMethod("scfl")).ok()) << name[field];
  }
}

// ---------------------------------------------------------------------------------------------
// GbsServer: the observation statistics

TEST(RecipeServerTest, ObservationStatsMergeLikeOnePassOverEveryRow) {
  GbsServerOptions o = Small();
  o.normalize_observations = true;
  GbsServer server = Make(o);
  EXPECT_EQ(server.observation_stats().num_objectives(), 3);
  EXPECT_EQ(server.observation_stats().count(), 0.0);
  Rng rng(3);
  // Three learners of different counts, scales and offsets (one with no observation).
  const Eigen::MatrixXd a = RandomRows(4, 3, rng, 100.0, 500.0);
  const Eigen::MatrixXd b = RandomRows(7, 3, rng, 1.0, -3.0);
  const Eigen::MatrixXd c = RandomRows(1, 3, rng, 10.0, 0.0);
  absl::StatusOr<align::RewardStats> g =
      server.MergeObservationStats({StatsOf(a), align::RewardStats(3), StatsOf(b), StatsOf(c)});
  ASSERT_TRUE(g.ok()) << g.status();
  Eigen::MatrixXd all(12, 3);
  all << a, b, c;
  ExpectStatsNear(*g, StatsOf(all));
  ExpectSameStats(server.observation_stats(), *g);  // what is broadcast is what is kept

  // The next interval merges into them (never reset): the moments of all 20 rows.
  const Eigen::MatrixXd d = RandomRows(8, 3, rng, 50.0, 20.0);
  g = server.MergeObservationStats({StatsOf(d)});
  ASSERT_TRUE(g.ok()) << g.status();
  Eigen::MatrixXd both(20, 3);
  both << all, d;
  ExpectStatsNear(*g, StatsOf(both));
  // The reward statistics are not touched by the observation merge.
  EXPECT_EQ(server.global_stats().count(), 0.0);
}

TEST(RecipeServerTest, ObservationStatsAreRefusedWhenOffOfTheWrongSizeOrHuge) {
  GbsServer off = Make(Small());
  EXPECT_EQ(off.observation_stats().num_objectives(), 0);
  absl::StatusOr<align::RewardStats> r = off.MergeObservationStats({align::RewardStats(3)});
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(r.status().message(), HasSubstr("training.normalize_observations"));

  GbsServerOptions o = Small();
  o.normalize_observations = true;
  GbsServer server = Make(o);
  Rng rng(8);
  ASSERT_TRUE(server.MergeObservationStats({StatsOf(RandomRows(5, 3, rng))}).ok());
  const align::RewardStats kept = server.observation_stats();
  const std::string saved = server.Save();
  auto expect_refused = [&](const std::vector<align::RewardStats>& clients, const char* what) {
    absl::StatusOr<align::RewardStats> s = server.MergeObservationStats(clients);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_THAT(s.status().message(), HasSubstr(what));
    ExpectSameStats(server.observation_stats(), kept);
    EXPECT_TRUE(server.Save() == saved) << what;
  };
  const align::RewardStats good = StatsOf(RandomRows(3, 3, rng));
  expect_refused({good, align::RewardStats(4)}, "clients[1] has 4 features");
  expect_refused({align::RewardStats(kK)}, "clients[0] has 5 features");
  const Eigen::VectorXd mean = Eigen::VectorXd::Constant(3, 0.5), m2 = Eigen::VectorXd::Ones(3);
  Eigen::VectorXd huge_mean = mean;
  huge_mean[1] = 1e308;  // finite, but the merge overflows
  expect_refused({good, *align::RewardStats::FromMoments(10, huge_mean, m2)}, "clients[1].mean");
  Eigen::VectorXd huge_m2 = m2;
  huge_m2[2] = 1e300;
  expect_refused({*align::RewardStats::FromMoments(10, mean, huge_m2)}, "clients[0].m2");
  expect_refused({good, *align::RewardStats::FromMoments(1e300, mean, m2)}, "clients[1].count");
  // And a valid merge still works afterwards.
  EXPECT_TRUE(server.MergeObservationStats({good}).ok());
  EXPECT_EQ(server.observation_stats().count(), kept.count() + 3);
}

TEST(RecipeServerTest, MergeIntervalIsAllOrNothing) {
  GbsServerOptions o = Small();
  o.normalize_observations = true;
  GbsServer server = Make(o);
  Rng rng(12);
  std::vector<IntervalStats> clients(2);
  Eigen::MatrixXd obs_rows[2], reward_rows[2];
  for (int j = 0; j < 2; ++j) {
    obs_rows[j] = RandomRows(6 + j, 3, rng, 20.0, 100.0);
    reward_rows[j] = RandomRows(6 + j, kK, rng);
    clients[j].observations = StatsOf(obs_rows[j]);
    clients[j].rewards = StatsOf(reward_rows[j]);
  }
  absl::StatusOr<IntervalStats> g = server.MergeInterval(clients);
  ASSERT_TRUE(g.ok()) << g.status();
  Eigen::MatrixXd obs_all(13, 3), rew_all(13, kK);
  obs_all << obs_rows[0], obs_rows[1];
  rew_all << reward_rows[0], reward_rows[1];
  ExpectStatsNear(g->observations, StatsOf(obs_all));
  ExpectStatsNear(g->rewards, StatsOf(rew_all));
  ExpectSameStats(server.observation_stats(), g->observations);
  ExpectSameStats(server.global_stats(), g->rewards);

  // A bad reward entry after good observation entries: the observation statistics are left as
  // they were (the merge of the observations is undone), as is everything else.
  const std::string saved = server.Save();
  const align::RewardStats obs_before = server.observation_stats();
  std::vector<IntervalStats> bad = clients;
  bad[1].rewards = align::RewardStats(kK - 1);
  absl::StatusOr<IntervalStats> r = server.MergeInterval(bad);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("clients[1]"));
  ExpectSameStats(server.observation_stats(), obs_before);
  EXPECT_TRUE(server.Save() == saved);
  // A huge reward mean too.
  bad = clients;
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(kK);
  mean[0] = 1e308;
  bad[0].rewards = *align::RewardStats::FromMoments(3, mean, Eigen::VectorXd::Zero(kK));
  EXPECT_FALSE(server.MergeInterval(bad).ok());
  ExpectSameStats(server.observation_stats(), obs_before);
  EXPECT_TRUE(server.Save() == saved);
  // A bad observation entry: the rewards are not merged either.
  bad = clients;
  bad[0].observations = align::RewardStats(2);
  r = server.MergeInterval(bad);
  EXPECT_THAT(r.status().message(), HasSubstr("MergeObservationStats: clients[0]"));
  EXPECT_TRUE(server.Save() == saved);

  // With normalisation off, observations must be empty; the broadcast has 0 features.
  GbsServer off = Make(Small());
  const std::string off_saved = off.Save();
  r = off.MergeInterval(clients);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("clients[0] sent observation statistics"));
  EXPECT_THAT(r.status().message(), HasSubstr("training.normalize_observations"));
  EXPECT_TRUE(off.Save() == off_saved);
  std::vector<IntervalStats> rewards_only = clients;
  for (IntervalStats& c : rewards_only) c.observations = align::RewardStats(0);
  g = off.MergeInterval(rewards_only);
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_EQ(g->observations.num_objectives(), 0);
  ExpectStatsNear(g->rewards, StatsOf(rew_all));
  // ... and equals MergeStats of the rewards alone, bit for bit.
  GbsServer plain = Make(Small());
  absl::StatusOr<align::RewardStats> m = plain.MergeStats({clients[0].rewards, clients[1].rewards});
  ASSERT_TRUE(m.ok());
  ExpectSameStats(g->rewards, *m);
  EXPECT_TRUE(plain.Save() == off.Save());
}

// ---------------------------------------------------------------------------------------------
// GbsServer: ValueNorm

TEST(RecipeServerTest, ValueNormTracksTheReturnsAndDeStandardisesTheNextValues) {
  GbsServerOptions o = Small();
  o.normalize_values = true;
  GbsServer server = Make(o);
  EXPECT_EQ(server.value_stats().num_objectives(), kK);
  EXPECT_EQ(server.observation_stats().num_objectives(), 0);
  EXPECT_EQ(Make(Small()).value_stats().num_objectives(), 0);  // off: empty
  constexpr int kT = 6;
  const rl::GaeOptions gae{.gamma = static_cast<nn::Scalar>(o.gamma),
                           .lambda = static_cast<nn::Scalar>(o.gae_lambda)};
  const std::vector<bool> dones(kT, false);
  Rng rng(31);
  // Interval 1: no statistics yet, the critic's outputs are the values.
  const Interval in1 = RandomInterval(o, kT, rng);
  const nn::Mlp critic0 = server.critic();
  Eigen::MatrixXd returns1(o.num_agents * kT, kK);
  nn::Matrix inputs1(o.state_dim + o.num_agents, o.num_agents * kT);
  std::vector<nn::Matrix> want1;
  for (int i = 0; i < o.num_agents; ++i) {
    const nn::Matrix x = CriticInput(in1.states, i, o.num_agents);
    const nn::Matrix values = critic0.Forward(x).transpose();
    absl::StatusOr<rl::GaeResult> r = rl::VectorGae(in1.rewards[i], values, dones, gae);
    ASSERT_TRUE(r.ok());
    want1.push_back(r->advantages);
    returns1.middleRows(i * kT, kT) = r->returns.cast<double>();
    inputs1.middleCols(i * kT, kT) = x.leftCols(kT);
  }
  absl::StatusOr<AdvantageSummary> a1 = server.ComputeAdvantages(in1.states, in1.rewards, false);
  ASSERT_TRUE(a1.ok()) << a1.status();
  const double tol = testing::Tol(1e-12, 1e-5);
  for (int i = 0; i < o.num_agents; ++i) EXPECT_TRUE(AllNear(a1->advantages[i], want1[i], tol)) << i;
  // value_stats are the moments of the interval's N T GAE returns (advantages + values).
  const align::RewardStats s1 = StatsOf(returns1);
  EXPECT_EQ(server.value_stats().count(), o.num_agents * kT);
  EXPECT_TRUE(AllNear(server.value_stats().Mean(), s1.Mean(), tol));
  EXPECT_TRUE(AllNear(server.value_stats().M2(), s1.M2(), tol));
  // The critic regressed the returns standardised with them: the loss before the fit is the
  // value loss of the initial critic against (G - mu) / (sigma + 1e-5).
  const Eigen::VectorXd mu1 = s1.Mean();
  const Eigen::VectorXd sigma1 = (s1.M2() / s1.count()).array().sqrt() + 1e-5;
  const nn::Matrix z1 = ((returns1.transpose().colwise() - mu1).array().colwise() / sigma1.array())
                            .matrix()
                            .cast<nn::Scalar>();
  EXPECT_NEAR(a1->value_loss_before, nn::ValueLoss(critic0.Forward(inputs1), z1, nullptr),
              testing::Tol(1e-10, 1e-4) * (1 + a1->value_loss_before));
  // The raw returns are far from standardised (offsets up to 8, scales up to 4.5): a loss against
  // them would be much larger.
  EXPECT_GT(nn::ValueLoss(critic0.Forward(inputs1), returns1.transpose().cast<nn::Scalar>(), nullptr),
            2 * a1->value_loss_before);

  // Interval 2: the values are the critic's outputs de-standardised with the statistics of
  // interval 1: V = out (sigma + 1e-5) + mu.
  const Interval in2 = RandomInterval(o, kT, rng);
  const nn::Mlp critic1 = server.critic();
  Eigen::MatrixXd returns2(o.num_agents * kT, kK);
  std::vector<nn::Matrix> want2, naive2;
  for (int i = 0; i < o.num_agents; ++i) {
    const nn::Matrix out = critic1.Forward(CriticInput(in2.states, i, o.num_agents)).transpose();
    const nn::Matrix values =
        ((out.cast<double>().array().rowwise() * sigma1.transpose().array()).rowwise() +
         mu1.transpose().array())
            .matrix()
            .cast<nn::Scalar>();
    absl::StatusOr<rl::GaeResult> r = rl::VectorGae(in2.rewards[i], values, dones, gae);
    ASSERT_TRUE(r.ok());
    want2.push_back(r->advantages);
    returns2.middleRows(i * kT, kT) = r->returns.cast<double>();
    naive2.push_back(rl::VectorGae(in2.rewards[i], out, dones, gae)->advantages);
  }
  absl::StatusOr<AdvantageSummary> a2 = server.ComputeAdvantages(in2.states, in2.rewards, false);
  ASSERT_TRUE(a2.ok()) << a2.status();
  for (int i = 0; i < o.num_agents; ++i) {
    EXPECT_TRUE(AllNear(a2->advantages[i], want2[i], testing::Tol(1e-10, 1e-4))) << i;
    // Not the advantages of the standardised outputs taken as values.
    EXPECT_GT((a2->advantages[i] - naive2[i]).norm(), 0.1 * naive2[i].norm()) << i;
  }
  // The statistics now hold both intervals' returns (2 N T samples).
  Eigen::MatrixXd both(2 * o.num_agents * kT, kK);
  both << returns1, returns2;
  const align::RewardStats s12 = StatsOf(both);
  EXPECT_EQ(server.value_stats().count(), 2 * o.num_agents * kT);
  EXPECT_TRUE(AllNear(server.value_stats().Mean(), s12.Mean(), testing::Tol(1e-10, 1e-4)));
  EXPECT_TRUE(AllNear(server.value_stats().M2(), s12.M2(), testing::Tol(1e-10, 1e-4)));
  // The explained variance compares the de-standardised values with the raw returns: finite and
  // at most 1 per head.
  ASSERT_EQ(a2->explained_variance.size(), kK);
  for (int k = 0; k < kK; ++k) {
    EXPECT_TRUE(std::isfinite(a2->explained_variance[k])) << k;
    EXPECT_LE(a2->explained_variance[k], 1.0) << k;
  }

  // A refused interval leaves the value statistics as they were.
  const std::string saved = server.Save();
  std::vector<nn::Matrix> bad = in2.rewards;
  bad[1](0, 0) = std::nan("");
  EXPECT_FALSE(server.ComputeAdvantages(in2.states, bad, false).ok());
  EXPECT_EQ(server.value_stats().count(), 2 * o.num_agents * kT);
  EXPECT_TRUE(server.Save() == saved);
}

// ---------------------------------------------------------------------------------------------
// GbsServer: the checkpoint

// A server with both statistics filled: an interval's merge and one critic fit.
GbsServer Trained(const GbsServerOptions& o) {
  GbsServer s = Make(o);
  Rng rng(44);
  std::vector<IntervalStats> clients(o.num_agents);
  for (IntervalStats& c : clients) {
    c.rewards = StatsOf(RandomRows(6, kK, rng));
    c.observations = o.normalize_observations ? StatsOf(RandomRows(6, o.obs_dim, rng, 7.0, 1.0 / 3))
                                              : align::RewardStats(0);
  }
  EXPECT_TRUE(s.MergeInterval(clients).ok());
  const Interval in = RandomInterval(o, 6, rng);
  EXPECT_TRUE(s.ComputeAdvantages(in.states, in.rewards, false).ok());
  return s;
}

TEST(RecipeServerTest, CheckpointRoundTripsBothStatisticsBitExactly) {
  GbsServerOptions o = Small();
  o.normalize_observations = true;
  o.normalize_values = true;
  const GbsServer a = Trained(o);
  ASSERT_GT(a.observation_stats().count(), 0.0);
  ASSERT_GT(a.value_stats().count(), 0.0);
  const std::string saved = a.Save();
  GbsServerOptions other = o;
  other.seed = 99;
  GbsServer b = Make(other);
  ASSERT_TRUE(b.Restore(saved).ok());
  ExpectSameStats(b.observation_stats(), a.observation_stats());
  ExpectSameStats(b.value_stats(), a.value_stats());
  EXPECT_TRUE(b.Save() == saved);
  // The restored server computes the identical next interval (its values use the value stats).
  GbsServer a2 = a;
  Rng rng(45);
  const Interval in = RandomInterval(o, 5, rng);
  absl::StatusOr<AdvantageSummary> x = a2.ComputeAdvantages(in.states, in.rewards, false);
  absl::StatusOr<AdvantageSummary> y = b.ComputeAdvantages(in.states, in.rewards, false);
  ASSERT_TRUE(x.ok() && y.ok());
  for (int i = 0; i < o.num_agents; ++i) EXPECT_TRUE(x->advantages[i] == y->advantages[i]) << i;
  EXPECT_TRUE(a2.Save() == b.Save());
}

TEST(RecipeServerTest, CheckpointOfTheOtherSettingIsRefusedNamingTheKey) {
  struct Setting {
    bool obs, values;
  };
  auto options = [](Setting s) {
    GbsServerOptions o = Small();
    o.normalize_observations = s.obs;
    o.normalize_values = s.values;
    return o;
  };
  auto on_off = [](bool b) { return b ? "on" : "off"; };
  const Setting settings[] = {{false, false}, {true, false}, {false, true}, {true, true}};
  for (const Setting written : settings) {
    const std::string saved = Trained(options(written)).Save();
    for (const Setting reader : settings) {
      SCOPED_TRACE(absl::StrCat("written obs ", written.obs, " values ", written.values,
                                ", reader obs ", reader.obs, " values ", reader.values));
      GbsServer server = Make(options(reader));
      const std::string before = server.Save();
      const absl::Status s = server.Restore(saved);
      if (written.obs == reader.obs && written.values == reader.values) {
        EXPECT_TRUE(s.ok()) << s;
        EXPECT_TRUE(server.Save() == saved);
        continue;
      }
      EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
      // The observation setting is checked first.
      const char* key = written.obs != reader.obs ? "training.normalize_observations"
                                                  : "training.normalize_values";
      const bool was = written.obs != reader.obs ? written.obs : written.values;
      EXPECT_THAT(std::string(s.message()),
                  HasSubstr(absl::StrCat("written with ", key, " ", on_off(was),
                                         ", this server has it ", on_off(!was))));
      EXPECT_TRUE(server.Save() == before);  // nothing restored
    }
  }
}

// ---------------------------------------------------------------------------------------------
// GbsServer: gradient-norm clipping

// A single client's round: FedAvg of one update is that update.
std::vector<align::ClientUpdate> One(const nn::Vector& g) {
  align::ClientUpdate u;
  u.client_id = 0;
  u.g = g;
  u.num_samples = 10;
  return {u};
}

nn::Vector RandomGradient(Eigen::Index p, double norm, Rng& rng) {
  nn::Vector g(p);
  for (Eigen::Index j = 0; j < p; ++j) g[j] = static_cast<nn::Scalar>(rng.Normal());
  g *= static_cast<nn::Scalar>(norm / static_cast<double>(g.norm()));
  return g;
}

TEST(RecipeServerTest, ActorClipTakesAdamsStepOfTheGradientScaledToTheMaxNorm) {
  constexpr double kMax = 0.5;
  GbsServerOptions o = Small();
  GbsServerOptions clipped_options = o;
  clipped_options.actor_max_grad_norm = kMax;
  GbsServerOptions loose_options = o;
  loose_options.actor_max_grad_norm = 1e6;  // never reached
  GbsServer off = Make(o, "fed_mappo"), clipped = Make(clipped_options, "fed_mappo"),
            loose = Make(loose_options, "fed_mappo");
  const nn::Vector theta0 = off.actor_params();
  ASSERT_TRUE(clipped.actor_params() == theta0);
  const Eigen::Index p = theta0.size();
  Rng rng(5);
  const nn::Vector g1 = RandomGradient(p, 0.1, rng);   // below the max: not clipped
  const nn::Vector g2 = RandomGradient(p, 1e3, rng);   // far above it
  const nn::Vector g3 = RandomGradient(p, 0.3, rng);

  // Adam stepped by hand, with and without the clip.
  nn::Adam adam_clip(p, nn::AdamOptions{.lr = o.actor_lr});
  nn::Adam adam_off(p, nn::AdamOptions{.lr = o.actor_lr});
  nn::Vector want_clip = theta0, want_off = theta0;
  for (const nn::Vector* g : {&g1, &g2, &g3}) {
    const double norm = static_cast<double>(g->norm());
    const nn::Vector scaled =
        norm > kMax ? nn::Vector(*g * static_cast<nn::Scalar>(kMax / norm)) : *g;
    want_clip = want_clip + adam_clip.Step(scaled);
    want_off = want_off + adam_off.Step(*g);
    for (GbsServer* s : {&off, &clipped, &loose}) ASSERT_TRUE(s->ApplyRound(One(*g)).ok());
  }
  // float32: each theta + dtheta rounds at eps |theta|; the steps are ~lr.
  const double tol = 3 * std::numeric_limits<nn::Scalar>::epsilon() *
                         (theta0.cwiseAbs().maxCoeff() + 1) +
                     1e-12 * o.actor_lr;
  EXPECT_LE((clipped.actor_params() - want_clip).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((off.actor_params() - want_off).cwiseAbs().maxCoeff(), tol);
  // The clip has an effect far above that tolerance.
  EXPECT_GT((clipped.actor_params() - off.actor_params()).cwiseAbs().maxCoeff(), 100 * tol);
  // A max the gradients never reach, and max 0, change nothing: bit for bit the unclipped run.
  EXPECT_TRUE(loose.actor_params() == off.actor_params());
  EXPECT_TRUE(loose.Save() == off.Save());
  // The clipped server's round summary reports the unclipped aggregate (what the clients sent).
  absl::StatusOr<RoundResult> r = clipped.ApplyRound(One(g2));
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->summary.g_agg_norm, 1e3, 1e3 * testing::Tol(1e-12, 1e-5));
}

TEST(RecipeServerTest, CriticClipHasAnEffectWhenTinyAndNoneWhenHuge) {
  GbsServerOptions o = Small();
  GbsServerOptions tiny_options = o, huge_options = o;
  tiny_options.critic_max_grad_norm = 1e-10;
  huge_options.critic_max_grad_norm = 1e30;
  GbsServer off = Make(o), tiny = Make(tiny_options), huge = Make(huge_options);
  const nn::Vector phi0 = off.critic().params();
  ASSERT_TRUE(tiny.critic().params() == phi0);
  Rng rng(9);
  const Interval in = RandomInterval(o, 8, rng);
  absl::StatusOr<AdvantageSummary> a_off = off.ComputeAdvantages(in.states, in.rewards, false);
  absl::StatusOr<AdvantageSummary> a_tiny = tiny.ComputeAdvantages(in.states, in.rewards, false);
  absl::StatusOr<AdvantageSummary> a_huge = huge.ComputeAdvantages(in.states, in.rewards, false);
  ASSERT_TRUE(a_off.ok() && a_tiny.ok() && a_huge.ok());
  EXPECT_GT(a_off->critic_steps, 0);
  // The advantages use the critic before the fit: the same in all three.
  for (int i = 0; i < o.num_agents; ++i) {
    EXPECT_TRUE(a_tiny->advantages[i] == a_off->advantages[i]);
    EXPECT_TRUE(a_huge->advantages[i] == a_off->advantages[i]);
  }
  // A clip never reached: the fit is the unclipped one, bit for bit.
  EXPECT_TRUE(huge.critic().params() == off.critic().params());
  EXPECT_TRUE(huge.Save() == off.Save());
  // A tiny clip: every minibatch gradient has norm 1e-10, far below Adam's eps per entry, so the
  // critic hardly moves, and its loss stays near the loss before the fit.
  const double moved_off = (off.critic().params() - phi0).norm();
  const double moved_tiny = (tiny.critic().params() - phi0).norm();
  ASSERT_GT(moved_off, 0.0);
  EXPECT_FALSE(tiny.critic().params() == off.critic().params());
  EXPECT_LT(moved_tiny, 0.01 * moved_off);
  EXPECT_LT(a_off->value_loss_after, a_off->value_loss_before);
  EXPECT_GT(a_tiny->value_loss_after, a_off->value_loss_after);
}

// ---------------------------------------------------------------------------------------------
// UavAgent

RunConfig Smoke(const std::vector<std::string>& overrides = {}) {
  std::vector<std::string> all = {"run.method=scfl"};
  all.insert(all.end(), overrides.begin(), overrides.end());
  absl::StatusOr<RunConfig> c =
      LoadRunConfig(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml", all);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

// The agents' runs: observation normalisation off / on (whatever the defaults).
RunConfig SmokePlain() { return Smoke({"training.normalize_observations=false"}); }
RunConfig SmokeNormalised() {
  return Smoke({"training.normalize_observations=true", "training.obs_clip=3"});
}

UavAgent MakeAgent(const RunConfig& c, const nn::Vector& actor, int id = 0) {
  absl::StatusOr<UavAgent> a = UavAgent::Create(id, c.run, *FindMethod("scfl"), actor);
  EXPECT_TRUE(a.ok()) << a.status();
  return *std::move(a);
}

nn::Vector InitialActor(const RunConfig& c) {
  absl::StatusOr<GbsServer> s = GbsServer::Create(ServerOptionsOf(c.run), *FindMethod("scfl"));
  EXPECT_TRUE(s.ok()) << s.status();
  return s->actor_params();
}

// Raw observations of an interval: obs_dim x T, of the env's scale (positions in metres, etc.).
nn::Matrix RawObservations(int obs_dim, int t_count, Rng& rng) {
  Eigen::MatrixXd m(obs_dim, t_count);
  for (int f = 0; f < obs_dim; ++f) {
    const double scale = f % 3 == 0 ? 300.0 : f % 3 == 1 ? 1.0 : 0.01;
    for (int t = 0; t < t_count; ++t) m(f, t) = scale * (rng.Normal() + 2.0 * (f % 2));
  }
  return m.cast<nn::Scalar>();
}

// Runs one interval: an action on every column of `obs`, then the last feedback. Returns the
// actions.
std::vector<Action> RunAgentInterval(UavAgent& agent, const nn::Matrix& obs) {
  const nn::Vector reward = nn::Vector::Constant(kK, 0.25);
  std::vector<Action> actions;
  for (Eigen::Index t = 0; t < obs.cols(); ++t) {
    const nn::Vector o = obs.col(t);
    absl::StatusOr<std::optional<Action>> a = agent.Step(t == 0 ? nullptr : &reward, false, &o, false);
    EXPECT_TRUE(a.ok()) << a.status();
    if (a.ok() && a->has_value()) actions.push_back(**a);
  }
  EXPECT_TRUE(agent.Step(&reward, false, nullptr, false).ok());
  return actions;
}

TEST(RecipeAgentTest, ReportsTheRawMomentsAndActsOnTheNormalisedObservations) {
  const RunConfig c = SmokeNormalised();
  const int t_count = c.run.interval;
  const nn::Vector actor = InitialActor(c);
  UavAgent agent = MakeAgent(c, actor);
  ASSERT_TRUE(agent.normalizes_observations());
  const int d = agent.obs_dim();
  EXPECT_EQ(agent.LocalObservationStats().num_objectives(), d);
  EXPECT_EQ(agent.LocalObservationStats().count(), 0.0);
  Rng rng(21);

  // Interval 1: no statistics yet (the identity): the stored observations are the raw ones.
  const nn::Matrix raw1 = RawObservations(d, t_count, rng);
  RunAgentInterval(agent, raw1);
  ASSERT_EQ(agent.num_steps(), t_count);
  EXPECT_TRUE(agent.learner().buffer().Observations() == raw1);
  const align::RewardStats local1 = agent.LocalObservationStats();
  ExpectStatsNear(local1, StatsOf(raw1.cast<double>().transpose()));
  agent.EndInterval();
  EXPECT_EQ(agent.LocalObservationStats().num_objectives(), d);
  EXPECT_EQ(agent.LocalObservationStats().count(), 0.0);  // forgotten with the interval

  // The GBS's merged statistics for the next interval.
  ASSERT_TRUE(agent.SetObservationStats(local1).ok());
  ExpectSameStats(agent.obs_normalizer().stats(), local1);
  ObsNormalizer reference(d, 3.0);
  ASSERT_TRUE(reference.SetStats(local1).ok());

  // Interval 2: it acts on, and stores, the normalised observations; it reports the RAW moments.
  const nn::Matrix raw2 = RawObservations(d, t_count, rng);
  nn::Matrix normed2;
  reference.Apply(raw2, &normed2);
  ASSERT_GT((normed2 - raw2).norm(), 1.0);
  // An agent without normalisation, of the same id and seed, given the normalised observations.
  UavAgent plain = MakeAgent(SmokePlain(), actor);
  ASSERT_FALSE(plain.normalizes_observations());
  RunAgentInterval(plain, raw1);  // the same act stream position
  plain.EndInterval();
  const std::vector<Action> acts = RunAgentInterval(agent, raw2);
  const std::vector<Action> plain_acts = RunAgentInterval(plain, normed2);
  ASSERT_EQ(acts.size(), plain_acts.size());
  for (size_t t = 0; t < acts.size(); ++t) {
    EXPECT_EQ(acts[t].action, plain_acts[t].action) << t;
    EXPECT_EQ(acts[t].log_prob, plain_acts[t].log_prob) << t;
  }
  EXPECT_TRUE(agent.learner().buffer().Observations() == normed2);
  EXPECT_TRUE(agent.learner().buffer().LogProbs() == plain.learner().buffer().LogProbs());
  ExpectStatsNear(agent.LocalObservationStats(), StatsOf(raw2.cast<double>().transpose()));
  // Not the normalised observations' moments (those are of order 1).
  EXPECT_GT((agent.LocalObservationStats().Mean() - StatsOf(normed2.cast<double>().transpose()).Mean())
                .cwiseAbs()
                .maxCoeff(),
            10.0);
  // The normaliser's statistics did not move within the interval.
  ExpectSameStats(agent.obs_normalizer().stats(), local1);
  EXPECT_EQ(plain.LocalObservationStats().num_objectives(), 0);
}

TEST(RecipeAgentTest, ObservationStatsAreRefusedWhenOffOrOfAnotherSize) {
  const RunConfig c = SmokeNormalised();
  const nn::Vector actor = InitialActor(c);
  UavAgent plain = MakeAgent(SmokePlain(), actor);
  absl::Status s = plain.SetObservationStats(align::RewardStats(plain.obs_dim()));
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(), HasSubstr("training.normalize_observations"));

  UavAgent agent = MakeAgent(c, actor);
  Rng rng(3);
  const align::RewardStats good =
      StatsOf(RawObservations(agent.obs_dim(), 4, rng).cast<double>().transpose());
  ASSERT_TRUE(agent.SetObservationStats(good).ok());
  s = agent.SetObservationStats(StatsOf(Eigen::MatrixXd::Ones(3, agent.obs_dim() + 1)));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  ExpectSameStats(agent.obs_normalizer().stats(), good);
  // An observation of the wrong size or with a NaN is refused naming the field, storing nothing.
  nn::Vector bad = nn::Vector::Zero(agent.obs_dim() + 1);
  EXPECT_THAT(agent.Step(nullptr, false, &bad, false).status().message(), HasSubstr("observation"));
  bad = nn::Vector::Zero(agent.obs_dim());
  bad[1] = std::nan("");
  EXPECT_THAT(agent.Step(nullptr, false, &bad, false).status().message(), HasSubstr("NaN"));
  EXPECT_EQ(agent.actions(), 0);
  EXPECT_EQ(agent.LocalObservationStats().count(), 0.0);
}

TEST(RecipeAgentTest, StateKeepsTheNormaliserAndRefusesTheOtherSetting) {
  const RunConfig c = SmokeNormalised();
  const int t_count = c.run.interval;
  const nn::Vector actor = InitialActor(c);
  UavAgent agent = MakeAgent(c, actor);
  const int d = agent.obs_dim();
  Rng rng(77);
  RunAgentInterval(agent, RawObservations(d, t_count, rng));
  const align::RewardStats stats = agent.LocalObservationStats();
  // Mid-interval (observations counted, not yet ended): refused.
  EXPECT_EQ(agent.SaveState().status().code(), absl::StatusCode::kFailedPrecondition);
  agent.EndInterval();
  ASSERT_TRUE(agent.SetObservationStats(stats).ok());
  absl::StatusOr<std::string> saved = agent.SaveState();
  ASSERT_TRUE(saved.ok()) << saved.status();

  UavAgent restored = MakeAgent(c, actor);
  ASSERT_TRUE(restored.RestoreState(*saved).ok());
  ExpectSameStats(restored.obs_normalizer().stats(), stats);
  EXPECT_EQ(restored.obs_normalizer().clip(), 3.0);
  EXPECT_EQ(*restored.SaveState(), *saved);
  // The restored agent acts identically (same stream, same normaliser).
  const nn::Matrix raw = RawObservations(d, t_count, rng);
  const std::vector<Action> a = RunAgentInterval(agent, raw);
  const std::vector<Action> b = RunAgentInterval(restored, raw);
  ASSERT_EQ(a.size(), b.size());
  for (size_t t = 0; t < a.size(); ++t) {
    EXPECT_EQ(a[t].action, b[t].action) << t;
    EXPECT_EQ(a[t].log_prob, b[t].log_prob) << t;
  }
  EXPECT_TRUE(agent.learner().buffer().Observations() == restored.learner().buffer().Observations());
  ExpectSameStats(agent.LocalObservationStats(), restored.LocalObservationStats());
  agent.EndInterval();
  restored.EndInterval();

  // The other setting is refused both ways, naming it, and changes nothing.
  UavAgent plain = MakeAgent(SmokePlain(), actor);
  const std::string plain_saved = *plain.SaveState();
  absl::Status s = plain.RestoreState(*saved);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("written with observation normalisation on, this run has it off"));
  EXPECT_EQ(*plain.SaveState(), plain_saved);
  UavAgent fresh = MakeAgent(c, actor);
  const std::string fresh_saved = *fresh.SaveState();
  s = fresh.RestoreState(plain_saved);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("written with observation normalisation off, this run has it on"));
  EXPECT_EQ(*fresh.SaveState(), fresh_saved);
  EXPECT_EQ(fresh.obs_normalizer().stats().count(), 0.0);
  // Truncated states are refused too.
  EXPECT_FALSE(fresh.RestoreState(saved->substr(0, saved->size() - 4)).ok());
  EXPECT_EQ(*fresh.SaveState(), fresh_saved);
}

}  // namespace
}  // namespace scfl::experiment
