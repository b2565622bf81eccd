#include "core/experiment/config.h"

#include "core/experiment/embedded.h"
#include "core/experiment/memory_budget.h"
#include <filesystem>
#include <fstream>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "gmock/gmock.h"
#include "tests/unit/experiment/config_test_util.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

std::string ConfigPath(const std::string& name) {
  return std::string(SCFL_SOURCE_DIR) + "/configs/" + name;
}

// The error message of parsing `yaml` (with `overrides`), or "" when it parsed.
std::string ErrorOf(const std::string& yaml, const std::vector<std::string>& overrides = {}) {
  return scfl::testing::ConfigErrorOf(yaml, overrides);
}

using scfl::testing::ParseOrDie;

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// ---------------------------------------------------------------------------------------------
// Defaults

TEST(ConfigTest, EmptyDocumentGivesTheDefaults) {
  const RunConfig c = ParseOrDie("");
  EXPECT_EQ(c.method, "scfl");
  EXPECT_EQ(c.seed, 1u);
  EXPECT_EQ(c.run.seed, 1u);
  ASSERT_EQ(c.run.chain.phases.size(), 3u);
  EXPECT_EQ(c.run.chain.phases[0].name, "urban");
  EXPECT_EQ(c.run.chain.phases[1].name, "suburban");
  EXPECT_EQ(c.run.chain.phases[2].name, "rural");
  EXPECT_EQ(c.run.chain.phases[2].users.layout, env::UserLayout::kRural);
  EXPECT_EQ(c.run.chain.phases[2].environment, "suburban");
  EXPECT_EQ(c.run.epochs, 10);
  EXPECT_EQ(ToYaml(c), ToYaml(RunConfig{}));
  EXPECT_EQ(ToYaml(ParseOrDie("# only a comment\n")), ToYaml(RunConfig{}));
}

TEST(ConfigTest, MissingKeysKeepTheirDefaults) {
  const RunConfig c = ParseOrDie(R"(
training: {epochs: 3}
env:
  channel: {bandwidth_hz: 10e6}
)");
  EXPECT_EQ(c.run.epochs, 3);
  EXPECT_EQ(c.run.interval, 50);
  EXPECT_EQ(c.run.minibatch, 64);
  EXPECT_EQ(c.run.env.channel.bandwidth_hz, 10e6);
  EXPECT_EQ(c.run.env.channel.carrier_hz, 2e9);
  EXPECT_EQ(c.run.env.horizon, 200);
  EXPECT_EQ(c.run.actor_lr, 1e-4);
  EXPECT_EQ(c.run.maddpg.warmup, 1000);
  // An empty section ("training:" with nothing under it) is an empty map.
  EXPECT_EQ(ParseOrDie("training:\n").run.epochs, 10);
}

TEST(ConfigTest, PresetsFillAChainEntryAndEveryFieldOverridesThem) {
  const RunConfig c = ParseOrDie(R"(
chain:
  - {preset: rural, episodes: 7, users: {num_users: 40}}
  - {preset: urban, name: city, environment: dense_urban, users: {num_hotspots: 6}}
  - {name: custom, users: {layout: gmm}}
)");
  const auto& p = c.run.chain.phases;
  ASSERT_EQ(p.size(), 3u);
  EXPECT_EQ(p[0].name, "rural");
  EXPECT_EQ(p[0].environment, "suburban");
  EXPECT_EQ(p[0].users.layout, env::UserLayout::kRural);
  EXPECT_EQ(p[0].episodes, 7);
  EXPECT_EQ(p[0].users.num_users, 40);
  EXPECT_EQ(p[1].name, "city");
  EXPECT_EQ(p[1].environment, "dense_urban");
  EXPECT_EQ(p[1].users.layout, env::UserLayout::kUrban);
  EXPECT_EQ(p[1].users.num_hotspots, 6);
  EXPECT_EQ(p[1].users.num_users, 100);
  EXPECT_EQ(p[1].episodes, 100);
  EXPECT_EQ(p[2].name, "custom");  // no preset: env::PhaseSpec{} plus the keys given
  EXPECT_EQ(p[2].users.layout, env::UserLayout::kSuburban);
  EXPECT_EQ(p[2].environment, env::PhaseSpec{}.environment);
}

TEST(ConfigTest, RewardSchemeAndGlobalGridAreParsed) {
  const RunConfig d = ParseOrDie("");
  EXPECT_EQ(d.run.env.reward.scheme, env::RewardScheme::kDifference);  // defaults
  EXPECT_EQ(d.run.env.obs_global_grid, 0);
  const RunConfig c = ParseOrDie("env: {reward: {scheme: team}, obs_global_grid: 4}");
  EXPECT_EQ(c.run.env.reward.scheme, env::RewardScheme::kTeam);
  EXPECT_EQ(c.run.env.reward.penalty_boundary, 0.1);  // the other reward keys keep their defaults
  EXPECT_EQ(c.run.env.obs_global_grid, 4);
  EXPECT_EQ(env::ObservationSize(c.run.env), 35 + 32);
  EXPECT_EQ(ParseOrDie("env: {reward: {scheme: difference}}").run.env.reward.scheme, env::RewardScheme::kDifference);
  EXPECT_EQ(ParseOrDie("env: {reward: {scheme: local}}").run.env.reward.scheme, env::RewardScheme::kLocal);
  const RunConfig o = ParseOrDie("", {"env.reward.scheme=team", "env.obs_global_grid=16"});
  EXPECT_EQ(o.run.env.reward.scheme, env::RewardScheme::kTeam);
  EXPECT_EQ(o.run.env.obs_global_grid, 16);
  EXPECT_EQ(ParseOrDie("env: {obs_global_grid: 0}").run.env.obs_global_grid, 0);
}

TEST(ConfigTest, SeedIsCopiedIntoTheRunOptionsAndTakesAll64Bits) {
  const RunConfig c = ParseOrDie("run: {seed: 18446744073709551615, method: fed_maddpg}");
  EXPECT_EQ(c.seed, 18446744073709551615ull);
  EXPECT_EQ(c.run.seed, c.seed);
  EXPECT_EQ(c.method, "fed_maddpg");
}

// ---------------------------------------------------------------------------------------------
// Refusals: every message starts with the full dotted key.

TEST(ConfigTest, UnknownKeysAreRefusedAtEveryLevel) {
  EXPECT_EQ(ErrorOf("foo: 1"), "foo: unknown key");
  EXPECT_EQ(ErrorOf("run: {method: scfl, sed: 3}"), "run.sed: unknown key");
  EXPECT_EQ(ErrorOf("env: {foo: 1}"), "env.foo: unknown key");
  EXPECT_EQ(ErrorOf("env: {channel: {carrier: 2e9}}"), "env.channel.carrier: unknown key");
  EXPECT_EQ(ErrorOf("chain: [{preset: urban, users: {M: 40}}]"), "chain.0.users.M: unknown key");
  EXPECT_EQ(ErrorOf("chain: [{preset: urban}, {preset: rural, epsiodes: 3}]"),
            "chain.1.epsiodes: unknown key");
  EXPECT_EQ(ErrorOf("maddpg: {num_agents: 3}"), "maddpg.num_agents: unknown key");  // set by the trainer
  EXPECT_EQ(ErrorOf("training: {epochs: 3, epochs: 4}"), "training.epochs: duplicate key");
}

TEST(ConfigTest, WrongTypesAreRefused) {
  EXPECT_THAT(ErrorOf("training: {epochs: five}"), StartsWith("training.epochs: expected an integer"));
  EXPECT_THAT(ErrorOf("training: {epochs: 2.5}"), StartsWith("training.epochs: expected an integer"));
  EXPECT_THAT(ErrorOf("training: {epochs: \"5\"}"),
              StartsWith("training.epochs: expected an integer, got the string \"5\""));
  EXPECT_THAT(ErrorOf("training: {epochs: [5]}"), StartsWith("training.epochs: expected an integer, got a list"));
  EXPECT_THAT(ErrorOf("training: {epochs: }"), StartsWith("training.epochs: expected an integer, got an empty value"));
  EXPECT_THAT(ErrorOf("training: {actor_lr: fast}"), StartsWith("training.actor_lr: expected a number"));
  EXPECT_THAT(ErrorOf("training: {actor_lr: .inf}"), StartsWith("training.actor_lr:"));
  EXPECT_THAT(ErrorOf("training: {actor_hidden: 128}"), StartsWith("training.actor_hidden: expected a list"));
  EXPECT_THAT(ErrorOf("training: {actor_hidden: [128, x]}"),
              StartsWith("training.actor_hidden.1: expected an integer"));
  EXPECT_THAT(ErrorOf("run: {seed: -1}"), StartsWith("run.seed: expected an unsigned integer"));
  EXPECT_THAT(ErrorOf("run: {method: [scfl]}"), StartsWith("run.method: expected a string"));
  EXPECT_THAT(ErrorOf("env: 3"), StartsWith("env: expected a map"));
  EXPECT_THAT(ErrorOf("chain: {preset: urban}"), StartsWith("chain: expected a list of phases"));
  EXPECT_THAT(ErrorOf("chain: [urban]"), StartsWith("chain.0: expected a map"));
  EXPECT_THAT(ErrorOf("- 1\n- 2\n"), StartsWith("(document): expected a map"));
}

TEST(ConfigTest, ListsOfTheWrongLengthAreRefused) {
  EXPECT_EQ(ErrorOf("env: {reward: {weights: [0.2, 0.3, 0.8, 1.2]}}"),
            "env.reward.weights: expected a list of 5 numbers, got 4 entries");
  EXPECT_EQ(ErrorOf("env: {gbs_position: [1000, 1000]}"),
            "env.gbs_position: expected a list of 3 numbers, got 2 entries");
  EXPECT_THAT(ErrorOf("env: {initial_xy: [[500, 500], [1500, 500, 3], [500, 1500], [1500, 1500]]}"),
              StartsWith("env.initial_xy.1: expected a list of 2 numbers, got 3 entries"));
  EXPECT_THAT(ErrorOf("env: {initial_xy: [[500, 500], [1500, 500]]}"),
              StartsWith("env.initial_xy: has 2 positions for env.num_uavs = 4 UAVs"));
  EXPECT_THAT(ErrorOf("chain: []"), StartsWith("chain: must have at least one phase"));
}

TEST(ConfigTest, OutOfRangeValuesAreRefused) {
  EXPECT_EQ(ErrorOf("training: {epochs: -1}"), "training.epochs: must be > 0 (got -1)");
  EXPECT_EQ(ErrorOf("training: {gamma: 1.5}"), "training.gamma: must be in [0, 1] (got 1.5)");
  EXPECT_EQ(ErrorOf("training: {cosine_delta: 0}"), "training.cosine_delta: must be in (0, 1] (got 0)");
  EXPECT_EQ(ErrorOf("chain: [{preset: urban, episodes: -3}]"), "chain.0.episodes: must be >= 0 (got -3)");
  EXPECT_EQ(ErrorOf("chain: [{preset: urban, users: {background_share: 1.5}}]"),
            "chain.0.users.background_share: must be in [0, 1] (got 1.5)");
  EXPECT_EQ(ErrorOf("env: {num_uavs: 65}"), "env.num_uavs: must be in [1, 64] (got 65)");
  EXPECT_EQ(ErrorOf("env: {channel: {bandwidth_hz: 0}}"),
            "env.channel.bandwidth_hz: must be > 0 (got 0)");
  EXPECT_EQ(ErrorOf("env: {h_min_m: 110, h_max_m: 90, h_init_m: 100}"),
            "env.h_max_m: must be >= env.h_min_m (110) (got 90)");
  EXPECT_THAT(ErrorOf("env: {h_init_m: 130}"), StartsWith("env.h_init_m: must be in [env.h_min_m"));
  EXPECT_THAT(ErrorOf("env: {area: {x_min: 100, x_max: 0}}"), StartsWith("env.area.x_max: must be >"));
  EXPECT_THAT(ErrorOf("env: {initial_xy: [[500, 500], [505, 500], [500, 1500], [1500, 1500]]}"),
              StartsWith("env.initial_xy.1: is closer than env.d_min_m (20) to env.initial_xy.0"));
  EXPECT_THAT(ErrorOf("env: {initial_xy: [[500, 500], [2500, 500], [500, 1500], [1500, 1500]]}"),
              StartsWith("env.initial_xy.1: [2500, 500] is outside env.area"));
  EXPECT_THAT(ErrorOf("chain: [{preset: urban}, {preset: urban}]"),
              StartsWith("chain.1.name: \"urban\" is already used by chain.0"));
  EXPECT_THAT(ErrorOf("chain: [{preset: urban, name: \"\"}]"), StartsWith("chain.0.name: must not be empty"));
  EXPECT_THAT(ErrorOf("maddpg: {batch_size: 64, replay_capacity: 32, warmup: 0}"),
              StartsWith("maddpg.replay_capacity: must be >= maddpg.batch_size (64)"));
  EXPECT_THAT(ErrorOf("maddpg: {replay_capacity: 500}"),
              StartsWith("maddpg.warmup: must be <= maddpg.replay_capacity (500)"));
  EXPECT_THAT(ErrorOf("training: {epochs: 99999999999}"), StartsWith("training.epochs: integer out of range"));
}

TEST(ConfigTest, UnknownNamesAreRefused) {
  EXPECT_THAT(ErrorOf("run: {method: magic}"),
              StartsWith("run.method: unknown method \"magic\" (expected scfl, "));
  EXPECT_EQ(ErrorOf("chain: [{preset: urban}, {preset: rural, environment: moon}]"),
            "chain.1.environment: unknown environment \"moon\" (expected suburban, urban, "
            "dense_urban or highrise)");
  EXPECT_EQ(ErrorOf("chain: [{preset: urban, users: {layout: urban}}]"),
            "chain.0.users.layout: unknown layout \"urban\" (expected thomas, gmm or poisson)");
  EXPECT_EQ(ErrorOf("chain: [{preset: lunar}]"),
            "chain.0.preset: unknown preset \"lunar\" (expected urban, suburban or rural)");
  EXPECT_EQ(ErrorOf("maddpg: {activation: sigmoid}"),
            "maddpg.activation: unknown activation \"sigmoid\" (expected tanh or relu)");
  EXPECT_EQ(ErrorOf("env: {reward: {scheme: global}}"),
            "env.reward.scheme: unknown reward scheme \"global\" (expected local, team or difference)");
  EXPECT_EQ(ErrorOf("", {"env.reward.scheme=Team"}),
            "env.reward.scheme: unknown reward scheme \"Team\" (expected local, team or difference)");
  EXPECT_THAT(ErrorOf("env: {reward: {scheme: [team]}}"),
              StartsWith("env.reward.scheme: expected a reward scheme name, got a list"));
  EXPECT_EQ(ErrorOf("env: {reward: {sceme: team}}"), "env.reward.sceme: unknown key");
}

TEST(ConfigTest, GlobalGridOutOfRangeIsRefused) {
  EXPECT_EQ(ErrorOf("env: {obs_global_grid: 17}"), "env.obs_global_grid: must be in [0, 16] (got 17)");
  EXPECT_EQ(ErrorOf("env: {obs_global_grid: -1}"), "env.obs_global_grid: must be in [0, 16] (got -1)");
  EXPECT_THAT(ErrorOf("env: {obs_global_grid: 2.5}"), StartsWith("env.obs_global_grid: expected an integer"));
  EXPECT_THAT(ErrorOf("env: {obs_global_grid: \"4\"}"), StartsWith("env.obs_global_grid: expected an integer"));
}

TEST(ConfigTest, SyntaxErrorsNameTheLine) {
  const std::string e = ErrorOf("run:\n  method: scfl\ntraining:\n  epochs: [1, 2\n");
  EXPECT_THAT(e, StartsWith("YAML syntax error at line "));
  const std::string e2 = ErrorOf("run: {method: scfl}\nenv:\n\t- x\n");
  EXPECT_THAT(e2, HasSubstr("line 3"));
  EXPECT_THAT(ErrorOf("a: 1\n---\nb: 2\n"), HasSubstr("2 YAML documents"));
}

// Found by tests/fuzz/config_yaml_fuzz.cc: yaml-cpp's LoadAll never ends on a stray top-level ','
// (it yields empty documents until memory runs out: std::bad_alloc, or the OOM killer on a
// service that got it in a Configure). It is refused in bounded time and memory instead.
TEST(ConfigTest, AStrayTopLevelCommaIsRefusedNotLoopedOn) {
  for (const std::string text : {",", ", a", ",0.80..0.users.num_users=40\nrun: {method: x}"}) {
    EXPECT_THAT(ErrorOf(text), HasSubstr("expected one")) << text;
  }
  // A single document still parses, a comment-only text is the empty config.
  EXPECT_TRUE(ParseRunConfig("run: {method: fed_mappo}\n").ok());
  EXPECT_TRUE(ParseRunConfig("# nothing\n").ok());
}

// ---------------------------------------------------------------------------------------------
// --set overrides

TEST(ConfigTest, OverridesTakeEffect) {
  const RunConfig c = ParseOrDie("training: {epochs: 3}\n",
                                 {"training.epochs=5", "run.method=fed_mappo", "chain.0.episodes=3",
                                  "env.reward.weights=[1, 0.3, 0.8, 1.2, 0.5]", "run.seed=9",
                                  "chain.2.users.num_users=140", "env.channel.noise_figure_db=7"});
  EXPECT_EQ(c.run.epochs, 5);
  EXPECT_EQ(c.method, "fed_mappo");
  EXPECT_EQ(c.seed, 9u);
  EXPECT_EQ(c.run.seed, 9u);
  // The document has no chain: the override edits the default chain.
  ASSERT_EQ(c.run.chain.phases.size(), 3u);
  EXPECT_EQ(c.run.chain.phases[0].episodes, 3);
  EXPECT_EQ(c.run.chain.phases[1].episodes, 100);
  EXPECT_EQ(c.run.chain.phases[2].users.num_users, 140);
  EXPECT_EQ(c.run.chain.phases[2].name, "rural");
  EXPECT_EQ(c.run.env.reward.weights[0], 1.0);
  EXPECT_EQ(c.run.env.reward.weights[4], 0.5);
  EXPECT_EQ(c.run.env.channel.noise_figure_db, 7.0);
}

TEST(ConfigTest, OverridesEditTheDocumentsOwnChainAndCanAppend) {
  const std::string doc = "chain:\n  - {preset: rural, episodes: 2}\n";
  const RunConfig c = ParseOrDie(doc, {"chain.0.users.num_users=40", "chain.1={preset: urban}",
                                       "chain.1.episodes=4", "env.reward.weights.2=0.9"});
  ASSERT_EQ(c.run.chain.phases.size(), 2u);
  EXPECT_EQ(c.run.chain.phases[0].users.layout, env::UserLayout::kRural);  // preset kept
  EXPECT_EQ(c.run.chain.phases[0].users.num_users, 40);
  EXPECT_EQ(c.run.chain.phases[0].episodes, 2);
  EXPECT_EQ(c.run.chain.phases[1].name, "urban");
  EXPECT_EQ(c.run.chain.phases[1].episodes, 4);
  EXPECT_EQ(c.run.env.reward.weights[2], 0.9);
  EXPECT_EQ(c.run.env.reward.weights[3], 1.2);
  // A later override wins; whitespace around the key is ignored.
  EXPECT_EQ(ParseOrDie("", {"training.epochs=4", " training.epochs =6"}).run.epochs, 6);
}

TEST(ConfigTest, BadOverridesAreRefusedAndNamed) {
  EXPECT_THAT(ErrorOf("", {"training.epochs"}), StartsWith("--set \"training.epochs\": expected KEY=VALUE"));
  EXPECT_THAT(ErrorOf("", {"=5"}), StartsWith("--set \"=5\": expected KEY=VALUE"));
  EXPECT_THAT(ErrorOf("", {"training..epochs=5"}), StartsWith("--set \"training..epochs=5\": empty key"));
  EXPECT_EQ(ErrorOf("", {"training.epoch=5"}), "training.epoch: unknown key");
  EXPECT_EQ(ErrorOf("", {"nonsense=1"}), "nonsense: unknown key");
  EXPECT_EQ(ErrorOf("", {"env.channel.foo.bar=1"}), "env.channel.foo: unknown key");
  EXPECT_EQ(ErrorOf("", {"training.epochs=abc"}), "training.epochs: expected an integer, got abc");
  EXPECT_EQ(ErrorOf("", {"training.epochs=0"}), "training.epochs: must be > 0 (got 0)");
  EXPECT_EQ(ErrorOf("", {"training.epochs="}), "training.epochs: expected an integer, got an empty value");
  EXPECT_EQ(ErrorOf("", {"env.reward.weights=[1, 2]"}),
            "env.reward.weights: expected a list of 5 numbers, got 2 entries");
  EXPECT_EQ(ErrorOf("", {"run.method=nope"}).substr(0, 34), "run.method: unknown method \"nope\" ");
  EXPECT_THAT(ErrorOf("", {"training.epochs=[1,"}), StartsWith("training.epochs: the --set value"));
  EXPECT_THAT(ErrorOf("run: {method: scfl}", {"run.method.x=1"}),
              StartsWith("run.method: is a single value"));
  EXPECT_EQ(ErrorOf("", {"run.method.x=1"}), "run.method: expected a string, got a map");
  EXPECT_THAT(ErrorOf("", {"chain.7.episodes=1"}), StartsWith("chain.7: no such entry: chain has 3 entries"));
  EXPECT_THAT(ErrorOf("chain: [{preset: urban}]", {"chain.first.episodes=1"}),
              StartsWith("chain: is a list; \"first\" is not an index"));
  // An override cannot repair nothing: the file's own errors stay errors.
  EXPECT_EQ(ErrorOf("training: {epochs: -1}", {"training.interval=5"}),
            "training.epochs: must be > 0 (got -1)");
  // ... but it can replace a bad value, since the edited tree is what is checked.
  EXPECT_EQ(ErrorOf("training: {epochs: -1}", {"training.epochs=2"}), "");
}

// ---------------------------------------------------------------------------------------------
// ToYaml

TEST(ConfigTest, ToYamlRoundTripsExactly) {
  RunConfig c;
  c.method = "fed_mappo_ewc";
  c.seed = 12345678901234ull;
  c.run.seed = c.seed;
  c.run.env.channel.noise_figure_db = 0.1 + 0.2;  // 0.30000000000000004
  c.run.env.reward.weights[1] = 1.0 / 3.0;
  c.run.env.propulsion.rho = 1e-300;
  c.run.env.gbs_position.z() = -0.0;
  c.run.actor_lr = 3.0e-5 * 1.1;
  c.run.actor_hidden = {};
  c.run.critic_hidden = {7, 9, 11};
  c.run.maddpg.activation = nn::Activation::kRelu;
  c.run.env.reward.scheme = env::RewardScheme::kDifference;
  c.run.env.obs_global_grid = 5;
  c.run.chain.phases = {env::RuralPhase(33, 4), env::UrbanPhase(120, 0)};
  c.run.chain.phases[0].name = "rural: 2, \"odd\" name";
  c.run.chain.phases[1].name = "true";
  c.run.chain.phases[1].users.alpha_m = 0.7000000000000001;
  const std::string yaml = ToYaml(c);
  const RunConfig back = ParseOrDie(yaml);
  EXPECT_EQ(ToYaml(back), yaml);  // ToYaml writes every configurable field
  EXPECT_EQ(back.method, c.method);
  EXPECT_EQ(back.seed, c.seed);
  EXPECT_TRUE(SameBits(back.run.env.channel.noise_figure_db, 0.1 + 0.2));
  EXPECT_TRUE(SameBits(back.run.env.reward.weights[1], 1.0 / 3.0));
  EXPECT_TRUE(SameBits(back.run.env.propulsion.rho, 1e-300));
  EXPECT_TRUE(SameBits(back.run.actor_lr, c.run.actor_lr));
  EXPECT_TRUE(back.run.actor_hidden.empty());
  EXPECT_EQ(back.run.critic_hidden, (std::vector<int>{7, 9, 11}));
  EXPECT_EQ(back.run.env.reward.scheme, env::RewardScheme::kDifference);
  EXPECT_EQ(back.run.env.obs_global_grid, 5);
  EXPECT_THAT(yaml, HasSubstr("scheme: difference"));
  EXPECT_THAT(yaml, HasSubstr("obs_global_grid: 5"));
  for (env::RewardScheme scheme : {env::RewardScheme::kLocal, env::RewardScheme::kTeam}) {
    RunConfig r;
    r.run.env.reward.scheme = scheme;
    EXPECT_EQ(ParseOrDie(ToYaml(r)).run.env.reward.scheme, scheme);
  }
  EXPECT_EQ(back.run.maddpg.activation, nn::Activation::kRelu);
  ASSERT_EQ(back.run.chain.phases.size(), 2u);
  EXPECT_EQ(back.run.chain.phases[0].name, "rural: 2, \"odd\" name");
  EXPECT_EQ(back.run.chain.phases[1].name, "true");
  EXPECT_EQ(back.run.chain.phases[1].episodes, 0);
  EXPECT_TRUE(SameBits(back.run.chain.phases[1].users.alpha_m, 0.7000000000000001));
  // Every key is written, defaults included, readable by a human.
  EXPECT_THAT(yaml, HasSubstr("kmeans_altitude_m: 100"));
  EXPECT_THAT(yaml, HasSubstr("actor_lr: 0.0001\n"));  // the maddpg default, shortest form
  EXPECT_THAT(yaml, HasSubstr("weights: [0.2, 0.3333333333333333, 0.8, 1.2, 0.8]"));
  EXPECT_THAT(yaml, HasSubstr("carrier_hz: 2e9\n"));
  EXPECT_THAT(yaml, HasSubstr("rho: 1e-300\n"));
  EXPECT_THAT(yaml, HasSubstr("noise_figure_db: 0.30000000000000004\n"));
}

// ---------------------------------------------------------------------------------------------
// The shipped configs

TEST(ConfigTest, PaperConfigHoldsTheTableIIValues) {
  absl::StatusOr<RunConfig> c = LoadRunConfig(ConfigPath("paper.yaml"));
  ASSERT_TRUE(c.ok()) << c.status();
  const RunOptions& t = c->run;
  EXPECT_EQ(c->method, "scfl");
  EXPECT_EQ(c->seed, 1u);
  // Table II, spatiotemporal environment settings.
  EXPECT_EQ(t.env.area.x_max - t.env.area.x_min, 2000.0);  // 2 x 2 km^2
  EXPECT_EQ(t.env.area.y_max - t.env.area.y_min, 2000.0);
  EXPECT_EQ(t.env.num_uavs, 4);
  EXPECT_EQ(t.env.h_min_m, 80.0);
  EXPECT_EQ(t.env.h_max_m, 120.0);
  EXPECT_EQ(t.env.horizon, 200);
  ASSERT_EQ(t.chain.phases.size(), 3u);
  const char* names[] = {"urban", "suburban", "rural"};
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(t.chain.phases[i].name, names[i]);
    EXPECT_EQ(t.chain.phases[i].episodes, 100);  // episodes per phase
    EXPECT_EQ(t.chain.phases[i].users.num_users, 100);
    EXPECT_EQ(t.chain.phases[i].users.alpha_m, 0.8);
    EXPECT_EQ(t.chain.phases[i].users.sigma_z_mps, 1.0);
  }
  // Table II, communication model.
  EXPECT_EQ(t.env.channel.carrier_hz, 2e9);
  EXPECT_EQ(t.env.channel.bandwidth_hz, 20e6);
  EXPECT_EQ(t.env.channel.noise_dbm_per_hz, -174.0);
  EXPECT_EQ(t.env.channel.uav_tx_dbm, 23.0);
  EXPECT_EQ(t.env.channel.gbs_tx_dbm, 43.0);
  EXPECT_EQ(t.env.channel.uav_gain_dbi, 2.0);
  EXPECT_EQ(t.env.channel.gbs_gain_dbi, 15.0);
  // Table II, propulsion.
  EXPECT_EQ(t.env.propulsion.p0_w, 79.856);
  EXPECT_EQ(t.env.propulsion.pi_w, 88.628);
  EXPECT_EQ(t.env.propulsion.u_tip_mps, 120.0);
  EXPECT_EQ(t.env.propulsion.v0_mps, 4.03);
  EXPECT_EQ(t.env.propulsion.d0, 0.6);
  EXPECT_EQ(t.env.propulsion.rho, 1.225);
  EXPECT_EQ(t.env.propulsion.s, 0.05);
  EXPECT_EQ(t.env.propulsion.area_m2, 0.503);
  // Table II, learning.
  EXPECT_EQ(t.actor_lr, 1e-4);
  EXPECT_EQ(t.critic_lr, 1e-3);
  EXPECT_EQ(t.actor_hidden, (std::vector<int>{128, 128}));
  EXPECT_EQ(t.critic_hidden, (std::vector<int>{128, 128}));
  EXPECT_EQ(t.gamma, 0.99);
  EXPECT_EQ(t.gae_lambda, 0.95);
  EXPECT_EQ(t.minibatch, 64);
  EXPECT_EQ(t.epochs, 10);
  EXPECT_EQ(t.interval, 50);
  const double w[] = {0.2, 0.3, 0.8, 1.2, 0.8};
  for (int k = 0; k < 5; ++k) EXPECT_EQ(t.env.reward.weights[k], w[k]) << k;
  // And nothing else differs from the built-in defaults (which are the SPEC / Table II values).
  EXPECT_EQ(ToYaml(*c), ToYaml(RunConfig{}));
}

TEST(ConfigTest, ShippedConfigsLoadAndRoundTrip) {
  for (const char* name : {"paper.yaml", "smoke.yaml", "quick.yaml"}) {
    SCOPED_TRACE(name);
    absl::StatusOr<RunConfig> c = LoadRunConfig(ConfigPath(name));
    ASSERT_TRUE(c.ok()) << c.status();
    const std::string yaml = ToYaml(*c);
    absl::StatusOr<RunConfig> back = ParseRunConfig(yaml);
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(ToYaml(*back), yaml);
  }
  absl::StatusOr<RunConfig> smoke = LoadRunConfig(ConfigPath("smoke.yaml"));
  ASSERT_TRUE(smoke.ok());
  EXPECT_EQ(smoke->run.env.horizon, 20);
  EXPECT_EQ(smoke->run.chain.phases.size(), 3u);
  EXPECT_EQ(smoke->run.chain.phases[1].users.layout, env::UserLayout::kSuburban);
  absl::StatusOr<RunConfig> quick = LoadRunConfig(ConfigPath("quick.yaml"), {"run.method=fed_mappo"});
  ASSERT_TRUE(quick.ok());
  EXPECT_EQ(quick->method, "fed_mappo");
  EXPECT_EQ(quick->run.env.horizon, 200);
}

TEST(ConfigTest, LoadNamesTheFile) {
  absl::StatusOr<RunConfig> missing = LoadRunConfig("/nonexistent/run.yaml");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing.status().message()), HasSubstr("/nonexistent/run.yaml"));
  absl::StatusOr<RunConfig> bad = LoadRunConfig(ConfigPath("smoke.yaml"), {"training.epochs=-2"});
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()),
              StartsWith("training.epochs: must be > 0 (got -2) (in "));
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("smoke.yaml)"));
}

// The GBS hyperparameters of a config reach the server the trainer builds.
TEST(ConfigTest, TrainingHyperparametersReachTheGbsServer) {
  const RunConfig c = ParseOrDie("", {"training.actor_lr=3e-4", "training.critic_lr=2e-3",
                                      "training.gamma=0.9", "training.gae_lambda=0.8",
                                      "training.cosine_delta=0.05", "env.horizon=5",
                                      "chain=[{preset: urban, episodes: 1, users: {num_users: 8}}]"});
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> t = EmbeddedRun::Create(c.run, *FindMethod("scfl"));
  ASSERT_TRUE(t.ok()) << t.status();
  const GbsServer* server = (*t)->server();
  ASSERT_NE(server, nullptr);
  EXPECT_EQ(server->options().actor_lr, 3e-4);
  EXPECT_EQ(server->options().critic_lr, 2e-3);
  EXPECT_EQ(server->options().gamma, 0.9);
  EXPECT_EQ(server->options().gae_lambda, 0.8);
  EXPECT_EQ(server->options().cosine_delta, 0.05);
  EXPECT_EQ(server->options().seed, 1u);
  // RunOptions' own validator refuses them too (for callers that build options in code).
  RunOptions o = c.run;
  o.gae_lambda = 1.5;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("gae_lambda"));
  o = c.run;
  o.actor_lr = 0;
  EXPECT_THAT(std::string(Validate(o).message()), HasSubstr("actor_lr"));
}

// The smoke config is what tests and CI run: every method completes it quickly, and Fed-MADDPG
// actually updates (its warm-up and batch fit in the run).
TEST(ConfigTest, EveryMethodCompletesTheSmokeConfig) {
  absl::StatusOr<RunConfig> c = LoadRunConfig(ConfigPath("smoke.yaml"));
  ASSERT_TRUE(c.ok()) << c.status();
  for (const std::string& name : MethodNames()) {
    SCOPED_TRACE(name);
    absl::StatusOr<std::vector<EpisodeRow>> rows = RunEmbedded(c->run, *FindMethod(name));
    ASSERT_TRUE(rows.ok()) << rows.status();
    ASSERT_EQ(rows->size(), 6u);
    int rounds = 0;
    for (const EpisodeRow& r : *rows) rounds += r.rounds;
    if (FindMethod(name)->learner != LearnerKind::kStaticKmeans) {
      EXPECT_GT(rounds, 0);
    }
  }
}

}  // namespace
}  // namespace scfl::experiment

namespace scfl::experiment {
namespace {

// An empty file or a folder given as a config is refused naming it (it used to run the paper's
// whole job silently); a file with only comments counts as empty.
TEST(ConfigFileTest, AnEmptyFileOrAFolderIsRefusedNamingIt) {
  const std::string dir = ::testing::TempDir() + "/scfl_cfg_files";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (const std::string text : {"", "   \n\n", "# only a comment\n"}) {
    std::ofstream(dir + "/empty.yaml") << text;
    absl::StatusOr<RunConfig> c = LoadRunConfig(dir + "/empty.yaml");
    EXPECT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument) << "[" << text << "]";
    EXPECT_THAT(c.status().message(), HasSubstr(dir + "/empty.yaml: the config file is empty"));
  }
  absl::StatusOr<RunConfig> folder = LoadRunConfig(dir);
  EXPECT_EQ(folder.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(folder.status().message(), HasSubstr("is a directory, not a config file"));
  EXPECT_FALSE(ReadConfigFile(dir).ok());
  // An empty document as text (not a file) keeps its documented meaning: the defaults.
  EXPECT_TRUE(ParseRunConfig("").ok());
}

// Sizes that pass every range check but cannot fit in memory are refused up front, naming the key.
TEST(ConfigMemoryTest, SizesThatCannotFitAreRefusedNamingTheKey) {
  const std::string actor = ErrorOf("training: {actor_hidden: [100000, 100000]}\n");
  EXPECT_THAT(actor, HasSubstr("training.actor_hidden: the actor's 1e+10 parameters need about"));
  EXPECT_THAT(actor, HasSubstr("GiB"));
  const std::string users = ErrorOf("chain:\n  - {preset: urban, users: {num_users: 100000000}}\n");
  EXPECT_THAT(users, HasSubstr("chain.0.users.num_users: 1e+08 users need about"));
  const std::string critic = ErrorOf("training: {critic_hidden: [60000, 60000]}\n");
  EXPECT_THAT(critic, HasSubstr("training.critic_hidden"));
  const std::string replay =
      ErrorOf("run: {method: fed_maddpg}\nmaddpg: {replay_capacity: 2000000000}\n");
  EXPECT_THAT(replay, HasSubstr("maddpg.replay_capacity"));
  // The same sizes for a method that does not use them are not refused.
  EXPECT_TRUE(ParseRunConfig("run: {method: static_kmeans}\nmaddpg: {replay_capacity: 2000000000}\n").ok());
  // The paper's sizes fit easily, and a budget below their estimate refuses them too.
  absl::StatusOr<RunConfig> paper = LoadRunConfig(ConfigPath("paper.yaml"));
  ASSERT_TRUE(paper.ok());
  const MemoryEstimate e = EstimateMemory(*paper);
  EXPECT_GT(e.bytes, 1e5);
  EXPECT_LT(e.bytes, 1e9);
  EXPECT_TRUE(CheckMemoryBudget(*paper, 2 * e.bytes).ok());
  EXPECT_EQ(CheckMemoryBudget(*paper, e.bytes / 2).code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConfigCheckpointTest, EveryEpisodesDefaultsToOneAndIsChecked) {
  EXPECT_EQ(ParseOrDie("").checkpoint.every_episodes, 1);
  EXPECT_EQ(ParseOrDie("checkpoint: {every_episodes: 0}\n").checkpoint.every_episodes, 0);
  EXPECT_THAT(ErrorOf("checkpoint: {every_episodes: -1}\n"), HasSubstr("checkpoint.every_episodes"));
  EXPECT_THAT(ToYaml(ParseOrDie("checkpoint: {every_episodes: 3}\n")), HasSubstr("every_episodes: 3"));
}

// Quorum and rejoin: federation.quorum defaults to every UAV (and follows env.num_uavs), is checked
// against [1, env.num_uavs]; federation.learner_deadline_s against (0, 3600]. Refusals name the key.
TEST(ConfigFederationTest, QuorumDefaultsToEveryUavAndIsChecked) {
  EXPECT_EQ(ParseOrDie("").run.quorum, 4);
  EXPECT_EQ(ParseOrDie("").federation.learner_deadline_s, 30);
  const std::string two = "env: {num_uavs: 2, initial_xy: [[600, 700], [1400, 1300]]}\n";
  EXPECT_EQ(ParseOrDie(two).run.quorum, 2);
  EXPECT_EQ(ParseOrDie(two + "federation: {quorum: 1}\n").run.quorum, 1);
  EXPECT_EQ(ParseOrDie("", {"federation.quorum=3", "federation.learner_deadline_s=2.5"}).run.quorum,
            3);
  EXPECT_EQ(ParseOrDie("federation: {learner_deadline_s: 2.5}\n").federation.learner_deadline_s,
            2.5);
  EXPECT_EQ(ErrorOf(two + "federation: {quorum: 3}\n"),
            "federation.quorum: must be in [1, env.num_uavs] = [1, 2] (got 3)");
  EXPECT_EQ(ErrorOf("federation: {quorum: 0}\n"), "federation.quorum: must be in [1, 64] (got 0)");
  EXPECT_THAT(ErrorOf("federation: {quorum: 2.5}\n"), StartsWith("federation.quorum: "));
  EXPECT_THAT(ErrorOf("federation: {quorum: all}\n"), StartsWith("federation.quorum: "));
  EXPECT_EQ(ErrorOf("federation: {learner_deadline_s: 0}\n"),
            "federation.learner_deadline_s: must be in (0, 3600] (got 0)");
  EXPECT_THAT(ErrorOf("federation: {learner_deadline_s: 4000}\n"),
              StartsWith("federation.learner_deadline_s: must be in (0, 3600]"));
  EXPECT_EQ(ErrorOf("federation: {qorum: 2}\n"), "federation.qorum: unknown key");
  EXPECT_THAT(ErrorOf("", {"federation.quorum=9"}), StartsWith("federation.quorum: "));
  // Written as the effective value, so the resolved config reads back the same.
  const RunConfig c = ParseOrDie("federation: {quorum: 3, learner_deadline_s: 7}\n");
  EXPECT_THAT(ToYaml(c), HasSubstr("federation:\n  quorum: 3\n  learner_deadline_s: 7\n"));
  EXPECT_EQ(ToYaml(ParseOrDie(ToYaml(c))), ToYaml(c));
  RunConfig code;  // built in code: quorum 0 is every UAV
  code.run.quorum = 0;
  EXPECT_THAT(ToYaml(code), HasSubstr("quorum: 4"));
}

}  // namespace
}  // namespace scfl::experiment
