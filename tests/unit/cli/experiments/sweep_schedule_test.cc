// `scfl sweep`'s schedule for its makespan (issue 22 item 3; cli/sweep_schedule.h): the cost model
// is the one docs/experiments.md states, the runs start longest expected time first, the ETA is
// the list schedule of what is left, recorded run times scale the model, --jobs defaults to cores.
#include "cli/sweep_schedule.h"

#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_format.h"
#include "cli/sweep.h"

namespace scfl::cli {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

const std::string kPaper = std::string(SCFL_SOURCE_DIR) + "/configs/paper.yaml";

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

experiment::RunConfig Paper(const std::vector<std::string>& sets) {
  absl::StatusOr<experiment::RunConfig> c = experiment::LoadRunConfig(kPaper, sets);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

// The formula of docs/experiments.md by hand, for paper.yaml (3 phases of 100 episodes, H = 200,
// N = 4, evaluation.episodes 10).
TEST(SweepSchedule, TheModelIsTheDocumentedFormula) {
  const double h = 200, n = 4, e = 100, t = 3, v = 10;
  auto by_hand = [&](LearnerCost c, double m, double policies) {
    const double env = m * 0.025;
    return 0.3 + 3 * (e * h * n * (c.learn_us + env) + t * v * h * policies * n * (c.infer_us + env)) / 1e6;
  };
  EXPECT_DOUBLE_EQ(ModelSeconds(Paper({}), *experiment::FindMethod("scfl")), by_hand({85, 6}, 100, 2));
  EXPECT_NEAR(ModelSeconds(Paper({}), *experiment::FindMethod("scfl")), 22.524, 1e-9);
  EXPECT_DOUBLE_EQ(ModelSeconds(Paper({}), *experiment::FindMethod("fed_maddpg")), by_hand({600, 6}, 100, 2));
  EXPECT_DOUBLE_EQ(ModelSeconds(Paper({}), *experiment::FindMethod("static_kmeans")), by_hand({0.5, 0.5}, 100, 1));
  // M per phase.
  const auto m40 = Paper({"chain.0.users.num_users=40", "chain.1.users.num_users=40", "chain.2.users.num_users=140"});
  const LearnerCost c = kMappoCost;
  const double expect = 0.3 + (2 * (e * h * n * (c.learn_us + 1.0) + t * v * h * 2 * n * (c.infer_us + 1.0)) +
                               (e * h * n * (c.learn_us + 3.5) + t * v * h * 2 * n * (c.infer_us + 3.5))) / 1e6;
  EXPECT_DOUBLE_EQ(ModelSeconds(m40, *experiment::FindMethod("fed_mappo")), expect);
}

// docs/experiments.md's table holds the constants the code uses (one cannot change without the other).
TEST(SweepSchedule, TheDocsStateTheConstantsTheCodeUses) {
  const std::string doc = Slurp(std::string(SCFL_SOURCE_DIR) + "/docs/experiments.md");
  auto row = [](const std::string& learner, LearnerCost c) {
    return absl::StrFormat("| %s | %g | %g |", learner, c.learn_us, c.infer_us);
  };
  EXPECT_THAT(doc, HasSubstr(row("MAPPO", kMappoCost)));
  EXPECT_THAT(doc, HasSubstr(row("MADDPG", kMaddpgCost)));
  EXPECT_THAT(doc, HasSubstr(row("k-means", kKmeansCost)));
  EXPECT_THAT(doc, HasSubstr(absl::StrFormat("`kEnvUsPerUavUser` = %g", kEnvUsPerUavUser)));
  EXPECT_THAT(doc, HasSubstr(absl::StrFormat("`kRunOverheadS` = %g", kRunOverheadS)));
}

TEST(SweepSchedule, TheRunsStartLongestFirst) {
  SweepOptions o;
  o.config_path = kPaper;
  o.out_dir = "x";
  o.methods = {"static_kmeans,scfl,fed_maddpg"};
  o.seeds = "1-2";
  o.grid = {"chain.*.users.num_users=40,140"};
  auto plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok()) << plan.status();
  std::vector<double> s;
  for (const SweepRun& r : plan->runs) s.push_back(r.model_seconds);
  std::vector<std::string> order;
  for (size_t i : LongestFirst(s)) order.push_back(plan->runs[i].id);
  // Fed-MADDPG at M = 140 first, K-means at M = 40 last; equal times keep the plan's order.
  EXPECT_THAT(order, ::testing::ElementsAre(
                         "fed_maddpg-seed1-num_users=140", "fed_maddpg-seed2-num_users=140",
                         "fed_maddpg-seed1-num_users=40", "fed_maddpg-seed2-num_users=40",
                         "scfl-seed1-num_users=140", "scfl-seed2-num_users=140", "scfl-seed1-num_users=40",
                         "scfl-seed2-num_users=40", "static_kmeans-seed1-num_users=140",
                         "static_kmeans-seed2-num_users=140", "static_kmeans-seed1-num_users=40",
                         "static_kmeans-seed2-num_users=40"));
}

TEST(SweepSchedule, TheEtaIsTheListScheduleOfWhatIsLeft) {
  // Two slots: one busy 10 s more, one free. 30 -> free slot (ends 30); 20 -> the slot free at 10
  // (ends 30); 5 -> the first free at 30 (ends 35).
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({10}, {30, 20, 5}, 2), 35);
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({}, {}, 2), 0);
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({-3}, {4}, 1), 4);  // a run over its time counts as ending now
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({}, {1, 1, 1, 1}, 4), 1);
  // Longest first beats the plan's order on a known grid (LPT): 3 x 1 s then 3 s, 2 slots.
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({}, {1, 1, 1, 3}, 2), 4);
  EXPECT_DOUBLE_EQ(ListScheduleMakespan({}, {3, 1, 1, 1}, 2), 3);
}

TEST(SweepSchedule, RecordedRunTimesScaleTheModel) {
  CostCalibration c;
  EXPECT_DOUBLE_EQ(c.Factor("scfl"), 1.0);
  c.Add("scfl", 10, 20);
  c.Add("scfl", 30, 40);
  c.Add("fed_maddpg", 100, 25);
  EXPECT_DOUBLE_EQ(c.Factor("scfl"), 60.0 / 40);
  EXPECT_DOUBLE_EQ(c.Factor("fed_maddpg"), 0.25);
  EXPECT_DOUBLE_EQ(c.Factor("fed_mappo"), 85.0 / 140);  // no record of its own: all records

  // From a sweep folder's markers, with the model of each folder's own config.
  const std::string dir = ::testing::TempDir() + "/scfl_schedule_records";
  fs::remove_all(dir);
  fs::create_directories(dir + "/a");
  fs::create_directories(dir + "/b");
  fs::create_directories(dir + "/c");
  const experiment::RunConfig cfg = Paper({"run.method=fed_maddpg"});
  for (const char* d : {"/a", "/b", "/c"}) std::ofstream(dir + d + "/config.yaml") << experiment::ToYaml(cfg);
  const double model = ModelSeconds(cfg, *experiment::FindMethod("fed_maddpg"));
  std::ofstream(dir + "/a/sweep-done.json") << "{\"id\": \"a\", \"seconds\": " << model / 5 << "}\n";
  std::ofstream(dir + "/b/sweep-done.json") << "{\"id\": \"b\", \"seconds\": 1, \"resumed_from_episode\": 299}\n";
  std::ofstream(dir + "/c/sweep-done.json") << "not json";
  const CostCalibration read = ReadRecordedTimes(dir);
  EXPECT_EQ(read.records(), 1);  // b was resumed, c is unreadable
  EXPECT_NEAR(read.Factor("fed_maddpg"), 0.2, 1e-12);
}

TEST(SweepSchedule, ADryRunListsTheStartOrderAndJobsDefaultToTheCores) {
  const std::string dir = ::testing::TempDir() + "/scfl_schedule_dry";
  fs::remove_all(dir);
  SweepOptions o;
  o.config_path = kPaper;
  o.out_dir = dir;
  o.methods = {"static_kmeans,fed_maddpg"};
  o.grid = {"chain.*.users.num_users=40,140"};
  o.dry_run = true;
  std::ostringstream out, err;
  ASSERT_EQ(RunSweep(o, out, err), 0) << err.str();
  std::vector<std::string> ids;
  std::istringstream lines(out.str());
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("sweep", 0) != 0) ids.push_back(line.substr(0, line.find('\t')));
  }
  EXPECT_THAT(ids, ::testing::ElementsAre("fed_maddpg-seed1-num_users=140", "fed_maddpg-seed1-num_users=40",
                                          "static_kmeans-seed1-num_users=140",
                                          "static_kmeans-seed1-num_users=40"));
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  EXPECT_THAT(out.str(), HasSubstr(absl::StrFormat("4 to run, %d at a time, ETA ", cores)));
  EXPECT_THAT(out.str(), HasSubstr("no recorded run times"));
}

}  // namespace
}  // namespace scfl::cli
