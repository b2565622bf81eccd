#include "core/experiment/results.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/experiment/config.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

EpisodeRow KnownRow() {
  EpisodeRow r;
  r.method = "scfl";
  r.seed = 3;
  r.phase = "urban";
  r.episode = 104;
  r.episode_in_phase = 4;
  r.num_users = 100;
  r.kpis.throughput_mbps = 12.5;
  r.kpis.jfi_rate = 0.1;  // 0.10000000000000001 with %.17g
  r.kpis.coverage = 0.75;
  r.kpis.min_qos_mbps = 1.0 / 3.0;
  r.kpis.jfi_load = 0.5;
  r.total_reward = -3.25;
  r.energy_j = 135000.0;
  r.violations = 2;
  r.rounds = 40;
  return r;
}

RoundSummary KnownSummary() {
  RoundSummary s;
  s.round = 17;
  s.client_ids = {0, 1, 2};
  s.weights = {0.25, 0.5, 0.25};
  s.cosines = {0.1, 0.9, -0.3};
  s.client_grad_norms = {1.5, 2.5, 3.5};
  s.conflicting_pairs = {1, 0, 2};
  s.conflicts_resolved = {2, 0, 3};
  s.g_agg_norm = 1.0 / 3.0;
  s.ewc_penalty = 0.0;
  s.ewc_grad_norm = 0.0;
  s.update_norm_before = 4.0;
  s.update_norm_after = 3.0;
  s.anchor_norms = {2.0};
  s.anchor_dot_before = {-1.25};
  s.anchor_dot_after = {0.0};
  s.num_projections = 1;
  s.step_norm = 3e-4;
  s.entropies = {1.875, 1.5, 0.1};
  s.approx_kls = {1e-3, 2.5e-3, 0.0};
  s.clip_fractions = {0.0, 0.125, 0.5};
  s.objective_grad_norms = {{0.5, 1.0, 1.5, 2.0, 2.5}, {0.25}, {}};
  return s;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::string FreshDir(const std::string& name) {
  const std::string dir = ::testing::TempDir() + "/scfl_results_test/" + name;
  std::filesystem::remove_all(dir);
  return dir;
}

TEST(ResultsTest, CsvHeaderAndLineAreExact) {
  EXPECT_EQ(EpisodesCsvHeader(),
            "method,seed,phase,episode,episode_in_phase,num_users,throughput_mbps,jfi_rate,coverage,"
            "min_qos_mbps,jfi_load,total_reward,energy_j,violations,rounds");
  EXPECT_EQ(EpisodeCsvLine(KnownRow()),
            "scfl,3,urban,104,4,100,12.5,0.10000000000000001,0.75,0.33333333333333331,0.5,-3.25,"
            "135000,2,40");
}

TEST(ResultsTest, CsvDoublesReadBackBitExactly) {
  EpisodeRow r = KnownRow();
  r.total_reward = std::nextafter(1.0, 2.0);
  const std::string line = EpisodeCsvLine(r);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  std::vector<std::string> fields;
  std::stringstream ss(line);
  for (std::string f; std::getline(ss, f, ',');) fields.push_back(f);
  ASSERT_EQ(fields.size(), 15u);
  EXPECT_EQ(std::stod(fields[11]), r.total_reward);
  EXPECT_EQ(std::stod(fields[9]), 1.0 / 3.0);
}

TEST(ResultsTest, CsvQuotesNamesThatNeedIt) {
  EpisodeRow r = KnownRow();
  r.phase = "urban, \"night\"";
  EXPECT_THAT(EpisodeCsvLine(r), ::testing::StartsWith("scfl,3,\"urban, \"\"night\"\"\",104,"));
}

TEST(ResultsTest, RoundJsonParsesBackWithTheRightValues) {
  const std::string line = RoundJsonLine("scfl", 7, 12, "suburban", KnownSummary());
  EXPECT_EQ(line.find('\n'), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(line);
  std::vector<std::string> keys;
  for (auto it = j.begin(); it != j.end(); ++it) keys.push_back(it.key());
  // nlohmann::json (not ordered_json) iterates keys sorted; compare as sets.
  std::vector<std::string> expected = {
      "method", "seed", "episode", "phase", "round", "client_ids", "weights", "cosines",
      "client_grad_norms", "conflicting_pairs", "conflicts_resolved", "g_agg_norm", "ewc_penalty",
      "ewc_grad_norm", "update_norm_before", "update_norm_after", "anchor_norms",
      "anchor_dot_before", "anchor_dot_after", "num_projections", "step_norm", "entropies",
      "approx_kls", "clip_fractions", "objective_grad_norms"};
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(keys, expected);
  EXPECT_EQ(j["method"], "scfl");
  EXPECT_EQ(j["seed"], 7u);
  EXPECT_EQ(j["episode"], 12);
  EXPECT_EQ(j["phase"], "suburban");
  EXPECT_EQ(j["round"], 17);
  EXPECT_EQ(j["client_ids"], (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(j["weights"].get<std::vector<double>>(), (std::vector<double>{0.25, 0.5, 0.25}));
  EXPECT_EQ(j["cosines"].get<std::vector<double>>(), (std::vector<double>{0.1, 0.9, -0.3}));
  EXPECT_EQ(j["client_grad_norms"].get<std::vector<double>>(), (std::vector<double>{1.5, 2.5, 3.5}));
  EXPECT_EQ(j["conflicting_pairs"], (std::vector<int>{1, 0, 2}));
  EXPECT_EQ(j["conflicts_resolved"], (std::vector<int>{2, 0, 3}));
  EXPECT_EQ(j["g_agg_norm"].get<double>(), 1.0 / 3.0);  // bit-exact
  EXPECT_EQ(j["ewc_penalty"].get<double>(), 0.0);
  EXPECT_EQ(j["ewc_grad_norm"].get<double>(), 0.0);
  EXPECT_EQ(j["update_norm_before"].get<double>(), 4.0);
  EXPECT_EQ(j["update_norm_after"].get<double>(), 3.0);
  EXPECT_EQ(j["anchor_norms"].get<std::vector<double>>(), (std::vector<double>{2.0}));
  EXPECT_EQ(j["anchor_dot_before"].get<std::vector<double>>(), (std::vector<double>{-1.25}));
  EXPECT_EQ(j["anchor_dot_after"].get<std::vector<double>>(), (std::vector<double>{0.0}));
  EXPECT_EQ(j["num_projections"], 1);
  EXPECT_EQ(j["step_norm"].get<double>(), 3e-4);
  EXPECT_EQ(j["entropies"].get<std::vector<double>>(), (std::vector<double>{1.875, 1.5, 0.1}));
  EXPECT_EQ(j["approx_kls"].get<std::vector<double>>(), (std::vector<double>{1e-3, 2.5e-3, 0.0}));
  EXPECT_EQ(j["clip_fractions"].get<std::vector<double>>(), (std::vector<double>{0.0, 0.125, 0.5}));
  EXPECT_EQ(j["objective_grad_norms"].get<std::vector<std::vector<double>>>(),
            (std::vector<std::vector<double>>{{0.5, 1.0, 1.5, 2.0, 2.5}, {0.25}, {}}));
  // The diagnostics come last, after the existing keys, in the documented order.
  EXPECT_NE(line.find(",\"step_norm\":0.0003,\"entropies\":[1.875,1.5,0.1],\"approx_kls\":["),
            std::string::npos)
      << line;
  const std::string tail = "\"objective_grad_norms\":[[0.5,1.0,1.5,2.0,2.5],[0.25],[]]}";
  ASSERT_GE(line.size(), tail.size());
  EXPECT_EQ(line.substr(line.size() - tail.size()), tail);
  // Keys are written in the documented order.
  EXPECT_EQ(line.rfind("{\"method\":\"scfl\",\"seed\":7,\"episode\":12,\"phase\":\"suburban\",\"round\":17,", 0), 0u);
}

TEST(ResultsTest, RoundJsonWritesNonFiniteValuesAsNull) {
  RoundSummary s = KnownSummary();
  s.g_agg_norm = std::numeric_limits<double>::quiet_NaN();
  s.cosines = {std::numeric_limits<double>::infinity()};
  s.entropies = {std::numeric_limits<double>::quiet_NaN()};
  s.objective_grad_norms = {{1.0, std::numeric_limits<double>::infinity()}};
  const nlohmann::json j = nlohmann::json::parse(RoundJsonLine("scfl", 1, 0, "urban", s));
  EXPECT_TRUE(j["g_agg_norm"].is_null());
  EXPECT_TRUE(j["cosines"][0].is_null());
  EXPECT_TRUE(j["entropies"][0].is_null());
  EXPECT_EQ(j["objective_grad_norms"][0][0].get<double>(), 1.0);
  EXPECT_TRUE(j["objective_grad_norms"][0][1].is_null());
}

TEST(ResultsTest, RunFolderWritesEveryFile) {
  const std::string dir = FreshDir("run") + "/nested/seed_1";
  RunConfig config;
  config.method = "fed_mappo";
  config.seed = 5;
  config.run.seed = 5;
  config.run.epochs = 3;
  absl::StatusOr<RunFolder> f = RunFolder::Create(dir, config);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->dir(), dir);
  EXPECT_TRUE(std::filesystem::is_directory(dir + "/checkpoints"));

  // config.yaml is the resolved config and reads back as it.
  absl::StatusOr<RunConfig> back = LoadRunConfig(dir + "/config.yaml");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(ToYaml(*back), ToYaml(config));
  EXPECT_EQ(back->run.epochs, 3);

  // The header is there before the first row (a live run can be tailed).
  EXPECT_EQ(ReadAll(dir + "/episodes.csv"), EpisodesCsvHeader() + "\n");
  ASSERT_TRUE(f->AppendEpisode(KnownRow()).ok());
  EpisodeRow second = KnownRow();
  second.episode = 105;
  ASSERT_TRUE(f->AppendEpisode(second).ok());
  const std::vector<std::string> csv = Lines(ReadAll(dir + "/episodes.csv"));  // flushed per line
  ASSERT_EQ(csv.size(), 3u);
  EXPECT_EQ(csv[0], EpisodesCsvHeader());
  EXPECT_EQ(csv[1], EpisodeCsvLine(KnownRow()));
  EXPECT_EQ(csv[2], EpisodeCsvLine(second));

  ASSERT_TRUE(f->AppendRound(4, "urban", KnownSummary()).ok());
  ASSERT_TRUE(f->AppendRound(5, "urban", KnownSummary()).ok());
  const std::vector<std::string> rounds = Lines(ReadAll(dir + "/rounds.jsonl"));
  ASSERT_EQ(rounds.size(), 2u);
  EXPECT_EQ(rounds[0], RoundJsonLine("fed_mappo", 5, 4, "urban", KnownSummary()));
  EXPECT_EQ(nlohmann::json::parse(rounds[1])["episode"], 5);

  const std::string bytes("ckpt\0\x01\xff\n\r end", 14);
  ASSERT_TRUE(f->WriteCheckpoint("urban", bytes).ok());
  EXPECT_EQ(ReadAll(dir + "/checkpoints/urban.ckpt"), bytes);
  ASSERT_TRUE(f->WriteCheckpoint("urban", "short").ok());  // replaced, not appended
  EXPECT_EQ(ReadAll(f->checkpoint_path("urban")), "short");
  for (const char* bad : {"", "..", "a/b", "..\\x"}) {
    absl::Status s = f->WriteCheckpoint(bad, "x");
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
  }

  // Creating the folder again starts the files afresh.
  absl::StatusOr<RunFolder> again = RunFolder::Create(dir, config);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(ReadAll(dir + "/episodes.csv"), EpisodesCsvHeader() + "\n");
  EXPECT_EQ(ReadAll(dir + "/rounds.jsonl"), "");
}

TEST(ResultsTest, RunFolderRefusesAnUncreatablePathAndNamesIt) {
  const std::string base = FreshDir("blocked");
  std::filesystem::create_directories(base);
  const std::string file = base + "/a_file";
  std::ofstream(file) << "not a folder";
  const std::string dir = file + "/run";
  absl::StatusOr<RunFolder> f = RunFolder::Create(dir, RunConfig{});
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(f.status().message()), HasSubstr(dir));
  absl::StatusOr<RunFolder> empty = RunFolder::Create("", RunConfig{});
  EXPECT_FALSE(empty.ok());
}

}  // namespace
}  // namespace scfl::experiment
