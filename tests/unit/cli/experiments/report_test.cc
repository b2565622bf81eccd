// `scfl report` (label experiments): BWT / forgetting and paired intervals against hand values on
// made-up run folders, a missing and a corrupt run named, figures or the markdown alone.
#include "cli/report.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/experiment/config.h"
#include "core/experiment/results.h"

namespace scfl::cli {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Rows of a tidy CSV as maps column -> value.
std::vector<std::map<std::string, std::string>> ReadTidy(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> head = absl::StrSplit(line, ',');
  std::vector<std::map<std::string, std::string>> rows;
  while (std::getline(in, line)) {
    std::vector<std::string> f = absl::StrSplit(line, ',');
    std::map<std::string, std::string> r;
    for (size_t i = 0; i < head.size() && i < f.size(); ++i) r[head[i]] = f[i];
    rows.push_back(r);
  }
  return rows;
}

double Find(const std::vector<std::map<std::string, std::string>>& rows,
            const std::map<std::string, std::string>& where, const std::string& col) {
  for (const auto& r : rows) {
    bool all = true;
    for (const auto& [k, v] : where) all = all && r.count(k) && r.at(k) == v;
    if (all) return std::stod(r.at(col));
  }
  ADD_FAILURE() << "no row for " << where.begin()->second << " ... in the tidy CSV";
  return NAN;
}

TEST(ReportStats, TIntervalMatchesHandValues) {
  const Interval i = TInterval({1, 2, 3, 4});
  EXPECT_EQ(i.n, 4);
  EXPECT_DOUBLE_EQ(i.mean, 2.5);
  EXPECT_NEAR(i.half, 3.182 * std::sqrt(5.0 / 3.0) / 2.0, 1e-12);  // sd = sqrt(5/3), t_{0.975,3}
  EXPECT_TRUE(std::isnan(TInterval({7}).half));
  EXPECT_DOUBLE_EQ(T975(9), 2.262);
  EXPECT_DOUBLE_EQ(T975(27), 2.060);  // between tabulated df: the smaller df's (wider) quantile
}

TEST(ReportStats, BwtAndForgettingMatchAHandComputedMatrix) {
  // R[i][j]: after task i, on task j. Task 0 rises after task 1, then falls: forgetting counts
  // from the best earlier value (0.8), BWT from the diagonal (0.5).
  const std::vector<std::vector<double>> r = {{0.5, 0.1, 0.2}, {0.8, 0.7, 0.3}, {0.6, 0.4, 0.9}};
  EXPECT_NEAR(BackwardTransfer(r), ((0.6 - 0.5) + (0.4 - 0.7)) / 2, 1e-12);  // -0.1
  EXPECT_NEAR(Forgetting(r), ((0.8 - 0.6) + (0.7 - 0.4)) / 2, 1e-12);        // 0.25
  EXPECT_TRUE(std::isnan(BackwardTransfer({{1.0}})));
}

// A run folder of made-up numbers: config.yaml of smoke.yaml's chain (2 episodes per phase),
// episodes.csv with KPI value `base + episode`, evaluations.csv where the trained policy after task
// i on phase j has coverage r[i][j] (every other KPI = coverage x 100).
void WriteRun(const std::string& dir, const std::string& method, int seed,
              const std::vector<std::vector<double>>& r, double base) {
  fs::create_directories(dir);
  auto cfg = experiment::LoadRunConfig(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml",
                                       {"run.method=" + method, "run.seed=" + std::to_string(seed)});
  ASSERT_TRUE(cfg.ok()) << cfg.status();
  std::ofstream(dir + "/config.yaml") << experiment::ToYaml(*cfg);
  const std::vector<std::string> phases = {"urban", "suburban", "rural"};
  std::ofstream ep(dir + "/episodes.csv");
  ep << experiment::EpisodesCsvHeader() << "\n";
  for (int e = 0; e < 6; ++e) {
    experiment::EpisodeRow row;
    row.method = method;
    row.seed = seed;
    row.phase = phases[e / 2];
    row.episode = e;
    row.episode_in_phase = e % 2;
    row.num_users = 20;
    const double v = base + e;
    row.kpis = {v, v, v, v, v};
    row.total_reward = v;
    ep << experiment::EpisodeCsvLine(row) << "\n";
  }
  std::ofstream ev(dir + "/evaluations.csv");
  ev << experiment::EvaluationsCsvHeader() << "\n";
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      for (int e = 0; e < 2; ++e) {  // two evaluation episodes, +-0.01 around r[i][j]
        experiment::EvaluationRow row;
        row.after_task = phases[i];
        row.policy = "trained";
        row.episode.method = method;
        row.episode.seed = seed;
        row.episode.phase = phases[j];
        row.episode.episode = e;
        row.episode.num_users = 20;
        const double c = r[i][j] + (e == 0 ? 0.01 : -0.01);
        row.episode.kpis.throughput_mbps = 100 * c;
        row.episode.kpis.jfi_rate = c;
        row.episode.kpis.coverage = c;
        row.episode.kpis.min_qos_mbps = 100 * c;
        row.episode.kpis.jfi_load = c;
        row.episode.total_reward = 100 * c;
        ev << experiment::EvaluationCsvLine(row) << "\n";
      }
    }
  }
  std::ofstream(dir + "/sweep-done.json") << "{}\n";
}

// A sweep folder: scfl and fed_mappo, seeds 1-3, plus a missing run and a corrupt one.
std::string MakeSweep(const std::string& name) {
  const std::string dir = ::testing::TempDir() + "/scfl_report_" + name;
  fs::remove_all(dir);
  nlohmann::json runs = nlohmann::json::array();
  auto add = [&](const std::string& method, int seed) {
    runs.push_back({{"id", method + "-seed" + std::to_string(seed)}, {"method", method}, {"seed", seed},
                    {"point", nlohmann::json::object()}, {"args", nlohmann::json::array()}});
  };
  for (int s = 1; s <= 3; ++s) {
    // scfl: diagonal 0.9, 0.8, 0.7; after rural, urban 0.9 - 0.05 s and suburban 0.8.
    const std::vector<std::vector<double>> ref = {{0.9, 0.3, 0.3}, {0.85, 0.8, 0.3}, {0.9 - 0.05 * s, 0.8, 0.7}};
    WriteRun(dir + "/scfl-seed" + std::to_string(s), "scfl", s, ref, 10 * s);
    // fed_mappo: the same, but its urban diagonal is 0.1 s higher (paired differences 0.1, 0.2, 0.3).
    auto other = ref;
    other[0][0] += 0.1 * s;
    WriteRun(dir + "/fed_mappo-seed" + std::to_string(s), "fed_mappo", s, other, 10 * s + 1);
    add("scfl", s);
    add("fed_mappo", s);
  }
  add("scfl", 4);  // never written: missing
  WriteRun(dir + "/fed_mappo-seed4", "fed_mappo", 4, {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}}, 0);
  fs::resize_file(dir + "/fed_mappo-seed4/episodes.csv", 400);  // cut mid-file: corrupt
  add("fed_mappo", 4);
  // A finished run of an earlier sweep into the folder (not in sweep.json) is reported too; an
  // unfinished one (no marker) is not.
  WriteRun(dir + "/static_kmeans-seed1", "static_kmeans", 1, {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}}, 0);
  WriteRun(dir + "/scfl_exact-seed1", "scfl_exact", 1, {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}}, 0);
  fs::remove(dir + "/scfl_exact-seed1/sweep-done.json");
  std::ofstream(dir + "/sweep.json") << nlohmann::json{{"config", "configs/smoke.yaml"}, {"runs", runs}, {"grid", nlohmann::json::array()}}.dump();
  return dir;
}

TEST(Report, ComputesTheClMatrixBwtForgettingAndPairedIntervalsAndNamesBadRuns) {
  const std::string dir = MakeSweep("hand");
  ReportOptions o;
  o.sweep_dir = dir;
  o.no_figures = true;
  std::ostringstream out, err;
  EXPECT_EQ(RunReport(o, out, err), 1);  // a missing and a corrupt run: reported, the rest too
  EXPECT_THAT(err.str(), HasSubstr("missing run " + dir + "/scfl-seed4"));
  EXPECT_THAT(err.str(), HasSubstr("corrupt run " + dir + "/fed_mappo-seed4: episodes.csv"));
  const std::string md = Slurp(dir + "/report.md");
  EXPECT_THAT(md, HasSubstr("`scfl-seed4`: missing"));
  EXPECT_THAT(md, HasSubstr("`fed_mappo-seed4`: corrupt"));
  EXPECT_THAT(md, HasSubstr("Figures: not drawn (--no-figures)"));
  EXPECT_THAT(out.str(), HasSubstr("| urban | scfl | 3 | 0.900 ± 0.000 |"));
  EXPECT_THAT(out.str(), HasSubstr("report: " + dir + "/report.md"));

  // BWT of scfl's reliability per seed: ((0.9 - 0.05 s - 0.9) + (0.8 - 0.8)) / 2 = -0.025 s, i.e.
  // -0.025, -0.05, -0.075: mean -0.05, sd 0.025, half 4.303 * 0.025 / sqrt 3. Forgetting per seed:
  // ((0.9 - (0.9 - 0.05 s)) + (0.8 - 0.8)) / 2 = 0.025 s (max over l of R[l][0] is R[0][0] = 0.9).
  const auto cl = ReadTidy(dir + "/tidy/cl_summary.csv");
  const std::map<std::string, std::string> scfl_cov = {{"method", "scfl"}, {"kpi", "coverage"}};
  EXPECT_NEAR(Find(cl, scfl_cov, "bwt_mean"), -0.05, 1e-9);
  EXPECT_NEAR(Find(cl, scfl_cov, "bwt_ci95"), 4.303 * 0.025 / std::sqrt(3.0), 1e-9);
  EXPECT_NEAR(Find(cl, scfl_cov, "forgetting_mean"), 0.05, 1e-9);
  // fed_mappo: urban diagonal 0.9 + 0.1 s, so BWT = ((0.9 - 0.05 s) - (0.9 + 0.1 s)) / 2 = -0.075 s.
  EXPECT_NEAR(Find(cl, {{"method", "fed_mappo"}, {"kpi", "coverage"}}, "bwt_mean"), -0.15, 1e-9);
  const auto matrix = ReadTidy(dir + "/tidy/cl_matrix.csv");
  EXPECT_NEAR(Find(matrix, {{"method", "scfl"}, {"kpi", "coverage"}, {"after_task", "rural"}, {"phase", "urban"}}, "mean"),
              0.8, 1e-9);

  // Paired: fed_mappo - scfl on urban right after urban: 0.1, 0.2, 0.3 -> 0.2 +- 4.303 * 0.1 / sqrt 3.
  const auto paired = ReadTidy(dir + "/tidy/paired.csv");
  const std::map<std::string, std::string> urban = {{"measure", "frozen_urban"}, {"method", "fed_mappo"}, {"kpi", "coverage"}};
  EXPECT_NEAR(Find(paired, urban, "mean"), 0.2, 1e-9);
  EXPECT_NEAR(Find(paired, urban, "ci95"), 4.303 * 0.1 / std::sqrt(3.0), 1e-9);
  EXPECT_EQ(Find(paired, urban, "n"), 3);
  // Throughput is 100 x coverage: differences 10, 20, 30.
  EXPECT_NEAR(Find(paired, {{"measure", "frozen_urban"}, {"method", "fed_mappo"}, {"kpi", "throughput_mbps"}}, "mean"), 20, 1e-7);
  // Terminal (Fig. 5): the last 10 (here: both) rural training episodes, 10 s + 4.5 for scfl,
  // 10 s + 5.5 for fed_mappo: paired difference exactly 1 with no spread.
  const std::map<std::string, std::string> term = {{"measure", "terminal"}, {"method", "fed_mappo"}, {"kpi", "jfi_load"}};
  EXPECT_NEAR(Find(paired, term, "mean"), 1.0, 1e-9);
  EXPECT_NEAR(Find(paired, term, "ci95"), 0.0, 1e-9);
  const auto terminal = ReadTidy(dir + "/tidy/terminal.csv");
  EXPECT_NEAR(Find(terminal, {{"method", "scfl"}, {"kpi", "jfi_load"}}, "mean"), 20 + 4.5, 1e-9);
  // Self-degradation (Fig. 6): R[rural][urban] - R[urban][urban] = -0.05 s for scfl.
  const auto self = ReadTidy(dir + "/tidy/self_degradation.csv");
  EXPECT_NEAR(Find(self, {{"method", "scfl"}, {"kpi", "coverage"}}, "mean"), -0.1, 1e-9);
  // The convergence curve: episode 3 of scfl is 10 s + 3 over seeds 1-3 -> 23.
  const auto conv = ReadTidy(dir + "/tidy/convergence.csv");
  EXPECT_NEAR(Find(conv, {{"method", "scfl"}, {"episode", "3"}}, "coverage_mean"), 23, 1e-9);
  const auto runs = ReadTidy(dir + "/tidy/runs.csv");
  EXPECT_EQ(runs.size(), 9u);  // the manifest's 8 and the earlier sweep's static_kmeans-seed1
  EXPECT_NEAR(Find(cl, {{"method", "static_kmeans"}, {"kpi", "coverage"}}, "bwt_mean"), 0, 1e-12);
  EXPECT_THAT(md, HasSubstr("1 of them finished runs of earlier sweeps"));
  EXPECT_THAT(md, Not(HasSubstr("scfl_exact")));
}

bool HaveMatplotlib() { return std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") == 0; }

TEST(Report, DrawsEveryFigureAsPngAndSvgWhenMatplotlibIsPresent) {
  if (!HaveMatplotlib()) GTEST_SKIP() << "no /usr/bin/python3 with matplotlib (python3-matplotlib)";
  const std::string dir = MakeSweep("figures");
  ReportOptions o;
  o.sweep_dir = dir;
  o.python = "/usr/bin/python3";
  o.quiet = true;
  std::ostringstream out, err;
  EXPECT_EQ(RunReport(o, out, err), 1);
  EXPECT_THAT(err.str(), Not(HasSubstr("figures.py failed")));
  for (const char* f : {"fig4_convergence", "fig5_scalability", "fig6_self_degradation", "cl_matrix"}) {
    for (const char* ext : {".png", ".svg"}) {
      const std::string p = dir + "/figures/" + f + ext;
      ASSERT_TRUE(fs::exists(p)) << p << "\n" << Slurp(dir + "/figures.log");
      EXPECT_GT(fs::file_size(p), 1000u) << p;
    }
  }
  EXPECT_THAT(Slurp(dir + "/report.md"), HasSubstr("![Fig. 4](figures/fig4_convergence.png)"));
}

TEST(Report, WritesTheMarkdownAloneSayingSoWithoutMatplotlib) {
  const std::string dir = MakeSweep("nomatplotlib");
  ReportOptions o;
  o.sweep_dir = dir;
  o.python = "/bin/false";  // an interpreter that cannot import matplotlib
  std::ostringstream out, err;
  EXPECT_EQ(RunReport(o, out, err), 1);
  EXPECT_FALSE(fs::exists(dir + "/figures"));
  const std::string md = Slurp(dir + "/report.md");
  EXPECT_THAT(md, HasSubstr("no python3 with matplotlib was found"));
  EXPECT_THAT(md, Not(HasSubstr("![")));
  EXPECT_THAT(out.str(), HasSubstr("no python3 with matplotlib"));
}

// One run folder of `scfl run` (no sweep): reported as a sweep of that one run.
TEST(Report, TakesOneRunFolder) {
  const std::string base = ::testing::TempDir() + "/scfl_report_one_run";
  fs::remove_all(base);
  fs::create_directories(base);
  const std::string run = base + "/scfl-seed4";
  const std::string cmd = std::string(SCFL_BIN_DIR) + "/scfl run --config " + SCFL_SOURCE_DIR +
                          "/configs/smoke.yaml --seed 4 --set env.horizon=5 --out " + run +
                          " --no-progress >" + base + "/run.log 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << Slurp(base + "/run.log");
  for (const std::string& dir : {run, run + "/"}) {
    ReportOptions o;
    o.sweep_dir = dir;
    o.no_figures = true;
    std::ostringstream out, err;
    ASSERT_EQ(RunReport(o, out, err), 0) << err.str();
    EXPECT_EQ(err.str(), "");
    const auto runs = ReadTidy(run + "/tidy/runs.csv");
    ASSERT_EQ(runs.size(), 1u);
    EXPECT_EQ(runs[0].at("run_id"), "scfl-seed4");
    EXPECT_EQ(runs[0].at("method"), "scfl");
    EXPECT_EQ(runs[0].at("seed"), "4");
    EXPECT_EQ(runs[0].at("status"), "ok");
    EXPECT_EQ(ReadTidy(run + "/tidy/episodes.csv").size(), 6u);  // smoke: 3 phases x 2 episodes
    const std::string md = Slurp(run + "/report.md");
    EXPECT_THAT(md, HasSubstr("# Run report: "));
    EXPECT_THAT(md, HasSubstr("One run folder (scfl seed 4)"));
    EXPECT_THAT(out.str(), HasSubstr("urban"));
  }
}

TEST(Report, BadInputExitsTwo) {
  ReportOptions o;
  o.sweep_dir = "/nonexistent-sweep";
  std::ostringstream out, err;
  EXPECT_EQ(RunReport(o, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("not a folder"));
  const std::string empty = ::testing::TempDir() + "/scfl_report_empty";
  fs::create_directories(empty);
  o.sweep_dir = empty;
  EXPECT_EQ(RunReport(o, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("no sweep.json and no run folders"));
}

}  // namespace
}  // namespace scfl::cli
