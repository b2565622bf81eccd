// `scfl sweep` (label experiments): grid expansion, resumption, a failing run, the Kubernetes Job.
#include "cli/sweep.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

namespace scfl::cli {
namespace {
namespace fs = std::filesystem;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Not;

const std::string kSmoke = std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml";
const std::string kScfl = std::string(SCFL_BIN_DIR) + "/scfl";

std::string Fresh(const std::string& name) {
  const std::string d = ::testing::TempDir() + "/scfl_sweep_" + name;
  fs::remove_all(d);
  return d;
}

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A sweep of seconds: smoke.yaml, 1 episode of 5 steps per phase, 1 evaluation episode.
SweepOptions Tiny(const std::string& out) {
  SweepOptions o;
  o.config_path = kSmoke;
  o.out_dir = out;
  o.sets = {"env.horizon=5", "evaluation.episodes=1"};
  o.grid = {"chain.*.episodes=1"};
  o.methods = {"scfl"};
  o.seeds = "1-3";
  o.jobs = 2;
  o.no_progress = true;
  o.scfl_binary = kScfl;
  return o;
}

TEST(SweepPlan, SeedsAndGridAxesParse) {
  EXPECT_THAT(*ParseSeeds("1-3,7"), ElementsAre(1, 2, 3, 7));
  EXPECT_THAT(*ParseSeeds("5"), ElementsAre(5));
  for (const char* bad : {"", "3-1", "a", "1,1", "1-2-3", "1,,2"}) EXPECT_FALSE(ParseSeeds(bad).ok()) << bad;
  auto axis = ParseGridAxis("env.reward.weights=[0.2,0.3,0.8,1.2,0.8],[1,1,1,1,1]");
  ASSERT_TRUE(axis.ok());
  EXPECT_EQ(axis->first, "env.reward.weights");
  EXPECT_THAT(axis->second, ElementsAre("[0.2,0.3,0.8,1.2,0.8]", "[1,1,1,1,1]"));
  EXPECT_FALSE(ParseGridAxis("novalues").ok());
  EXPECT_FALSE(ParseGridAxis("k=1,,2").ok());
  EXPECT_FALSE(ParseGridAxis("k=1,1").ok());
}

TEST(SweepPlan, ExpandsMethodsSeedsAndKeysInOrder) {
  SweepOptions o;
  o.config_path = kSmoke;
  o.out_dir = "out/sw/";
  o.methods = {"scfl,fed_mappo"};
  o.seeds = "1-2";
  o.grid = {"chain.*.users.num_users=10,20", "training.epochs=1,2"};
  o.sets = {"env.horizon=5"};
  auto plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->runs.size(), 16u);  // 2 methods x 2 seeds x 2 x 2
  // Grid point major (first key slowest), then seed, then method.
  EXPECT_EQ(plan->runs[0].id, "scfl-seed1-num_users=10-epochs=1");
  EXPECT_EQ(plan->runs[1].id, "fed_mappo-seed1-num_users=10-epochs=1");
  EXPECT_EQ(plan->runs[2].id, "scfl-seed2-num_users=10-epochs=1");
  EXPECT_EQ(plan->runs[4].id, "scfl-seed1-num_users=10-epochs=2");
  EXPECT_EQ(plan->runs[15].id, "fed_mappo-seed2-num_users=20-epochs=2");
  // chain.* becomes one override per phase of the config's chain (smoke: 3); the command line is
  // exactly `scfl run`'s.
  EXPECT_THAT(plan->runs[15].args,
              ElementsAre("run", "--config", kSmoke, "--method", "fed_mappo", "--seed", "2", "--set",
                          "env.horizon=5", "--set", "chain.0.users.num_users=20", "--set",
                          "chain.1.users.num_users=20", "--set", "chain.2.users.num_users=20", "--set",
                          "training.epochs=2", "--out", "out/sw/fed_mappo-seed2-num_users=20-epochs=2",
                          "--overwrite", "--no-progress"));
  EXPECT_EQ(plan->runs[15].expected_episodes, 6);
  EXPECT_THAT(plan->runs[15].resolved_yaml, HasSubstr("num_users: 20"));
}

TEST(SweepPlan, ASweepYamlGivesTheSameGridAndFlagsWin) {
  const std::string dir = Fresh("spec");
  fs::create_directories(dir);
  std::ofstream(dir + "/s.yaml") << "config: " << kSmoke
                                 << "\nmethods: [scfl, static_kmeans]\nseeds: 1-2\n"
                                    "grid:\n  chain.*.users.num_users: [10, 20]\nset: [env.horizon=5]\n";
  SweepOptions o;
  o.spec_path = dir + "/s.yaml";
  o.out_dir = dir + "/out";
  auto plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_EQ(plan->runs.size(), 8u);
  EXPECT_EQ(plan->runs[1].id, "static_kmeans-seed1-num_users=10");
  o.seeds = "3";
  plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok());
  EXPECT_EQ(plan->runs.size(), 4u);
  std::ofstream(dir + "/bad.yaml") << "config: " << kSmoke << "\nmethod: [scfl]\n";
  o.spec_path = dir + "/bad.yaml";
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("method: unknown key"));
}

TEST(SweepPlan, BadInputIsRefusedNamingTheProblem) {
  SweepOptions o;
  o.config_path = kSmoke;
  o.out_dir = "x";
  o.methods = {"scfl,nope"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("unknown method \"nope\""));
  o.methods = {"scfl"};
  // An override's error names the override, not the config file.
  o.sets = {"chain.0.episodes=0"};
  EXPECT_EQ(std::string(PlanSweep(o).status().message()),
            "--set chain.0.episodes=0: chain.0.episodes: must be > 0 (got 0; a phase of 0 episodes would be "
            "left out of the run)");
  o.sets = {};
  o.grid = {"chain.*.episodes=2,0"};
  EXPECT_EQ(std::string(PlanSweep(o).status().message()),
            "run scfl-seed1-episodes=0: --grid chain.*.episodes=0: chain.0.episodes: must be > 0 (got 0; a "
            "phase of 0 episodes would be left out of the run)");
  o.grid = {"training.epochs=2,-1"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("run scfl-seed1-epochs=-1: "));
  o.grid = {"training.nokey=1"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("nokey"));
  o.grid = {"env.*.x=1"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("only supported as chain.*"));
  o.grid = {};
  o.config_path = "/nonexistent.yaml";
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), HasSubstr("--config"));
  std::ostringstream out, err;
  o.config_path = kSmoke;
  o.out_dir = "";
  EXPECT_EQ(RunSweep(o, out, err), 2);
  EXPECT_THAT(err.str(), HasSubstr("--out"));
}

TEST(SweepPlan, AnUnknownMethodGetsTheNearestName) {
  SweepOptions o;
  o.config_path = kSmoke;
  o.out_dir = "x";
  o.methods = {"scfl,fed_mapo"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()),
              HasSubstr("--methods: unknown method \"fed_mapo\" (did you mean fed_mappo?); known: scfl, "));
  o.methods = {"zzzzzz"};
  EXPECT_THAT(std::string(PlanSweep(o).status().message()), Not(HasSubstr("did you mean")));
}

int DataRows(const std::string& csv) {
  std::ifstream in(csv);
  std::string line;
  int n = -1;
  while (std::getline(in, line)) n += line.empty() ? 0 : 1;
  return n;
}

// A run killed part-way (the sweep killed with it, a machine lost) is resumed from its resume
// state, not deleted and run again from its first episode; it ends with the uninterrupted bytes.
TEST(Sweep, AHalfDoneRunIsResumedNotRestarted) {
  const std::string base = Fresh("halfdone");
  fs::create_directories(base);
  SweepOptions o = Tiny(base + "/sweep");
  o.seeds = "1";
  o.sets = {"env.horizon=20", "evaluation.episodes=1"};
  o.grid = {"chain.*.episodes=10"};  // 30 episodes
  o.jobs = 1;
  auto plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok()) << plan.status();
  const SweepRun& run = plan->runs[0];
  // The uninterrupted run, for its bytes.
  SweepOptions whole = o;
  whole.out_dir = base + "/whole";
  std::ostringstream wo, we;
  ASSERT_EQ(RunSweep(whole, wo, we), 0) << wo.str() << we.str();
  const std::string whole_dir = base + "/whole/" + run.id;
  // A stand-in scfl that kills the real run (SIGKILL) once it has a resume state and 5 episodes.
  const std::string wrapper = base + "/killing-scfl.sh";
  std::ofstream(wrapper) << "#!/bin/sh\n" << kScfl << " \"$@\" &\npid=$!\n"
                         << "while kill -0 $pid 2>/dev/null; do\n"
                         << "  n=$(grep -c . '" << run.dir << "/episodes.csv' 2>/dev/null || echo 0)\n"
                         << "  if [ -f '" << run.dir << "/checkpoints/resume.state' ] && [ \"$n\" -ge 6 ]; then\n"
                         << "    kill -9 $pid; exit 9\n  fi\n  sleep 0.005\ndone\nwait $pid\n";
  fs::permissions(wrapper, fs::perms::owner_all);
  SweepOptions killing = o;
  killing.scfl_binary = wrapper;
  std::ostringstream ko, ke;
  const int first = RunSweep(killing, ko, ke);
  if (first == 0) GTEST_SKIP() << "the run finished before it could be killed";
  ASSERT_EQ(first, 1) << ko.str() << ke.str();
  const int rows = DataRows(run.dir + "/episodes.csv");
  ASSERT_GE(rows, 5);
  ASSERT_LT(rows, 30);
  int from = -1;
  ASSERT_TRUE(Resumable(run, &from));
  EXPECT_GT(from, 0);
  std::ofstream(run.dir + "/untouched") << "x";  // survives only if the folder is kept

  std::ostringstream ro, re;
  ASSERT_EQ(RunSweep(o, ro, re), 0) << ro.str() << re.str();
  EXPECT_THAT(ro.str(), HasSubstr(run.id + ": half-written (no sweep-done.json); resuming it at episode " +
                                  std::to_string(from) + " of 30"));
  EXPECT_TRUE(fs::exists(run.dir + "/untouched")) << "the folder was deleted and the run restarted";
  std::string why;
  EXPECT_TRUE(RunFinished(run, &why)) << why;
  for (const char* f : {"/episodes.csv", "/evaluations.csv", "/rounds.jsonl"}) {
    EXPECT_EQ(Slurp(run.dir + f), Slurp(whole_dir + f)) << f;
  }
  EXPECT_THAT(Slurp(base + "/sweep/logs/" + run.id + ".log"), HasSubstr("resum"));
  // Its marker says it was resumed: its seconds are not a whole run's (no cost-model record).
  const nlohmann::json marker = nlohmann::json::parse(Slurp(run.dir + "/sweep-done.json"));
  EXPECT_EQ(marker["resumed_from_episode"], from);
}

TEST(Sweep, ResumesSkippingFinishedRunsAndRedoingHalfWrittenOnes) {
  const std::string out = Fresh("resume");
  SweepOptions o = Tiny(out);
  std::ostringstream out1, err1;
  ASSERT_EQ(RunSweep(o, out1, err1), 0) << out1.str() << err1.str();
  auto plan = PlanSweep(o);
  ASSERT_TRUE(plan.ok());
  ASSERT_EQ(plan->runs.size(), 3u);
  std::vector<std::string> uninterrupted;
  for (const SweepRun& r : plan->runs) {
    std::string why;
    EXPECT_TRUE(RunFinished(r, &why)) << r.id << ": " << why;
    uninterrupted.push_back(Slurp(r.dir + "/episodes.csv") + Slurp(r.dir + "/evaluations.csv"));
  }
  const nlohmann::json manifest = nlohmann::json::parse(Slurp(out + "/sweep.json"));
  EXPECT_EQ(manifest["runs"].size(), 3u);
  EXPECT_EQ(manifest["runs"][0]["id"], "scfl-seed1-episodes=1");

  // Seed 1 finished (a file of ours shows whether it is left alone); seed 2 as a killed run leaves
  // it (no marker, episodes.csv cut short); seed 3's folder has a marker but a truncated episodes.csv.
  std::ofstream(plan->runs[0].dir + "/untouched") << "x";
  fs::remove(plan->runs[1].dir + "/sweep-done.json");
  fs::resize_file(plan->runs[1].dir + "/episodes.csv", 200);
  fs::resize_file(plan->runs[2].dir + "/episodes.csv", 200);
  std::string why;
  EXPECT_FALSE(RunFinished(plan->runs[1], &why));
  EXPECT_THAT(why, HasSubstr("half-written"));
  EXPECT_FALSE(RunFinished(plan->runs[2], &why));
  EXPECT_THAT(why, HasSubstr("episodes.csv has"));

  std::ostringstream out2, err2;
  ASSERT_EQ(RunSweep(o, out2, err2), 0) << out2.str() << err2.str();
  EXPECT_THAT(out2.str(), HasSubstr("1 already finished, 2 to run"));
  EXPECT_TRUE(fs::exists(plan->runs[0].dir + "/untouched"));
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(RunFinished(plan->runs[i], &why)) << why;
    EXPECT_EQ(Slurp(plan->runs[i].dir + "/episodes.csv") + Slurp(plan->runs[i].dir + "/evaluations.csv"),
              uninterrupted[i]) << plan->runs[i].id;
  }
  // A changed config is not "finished" for the new sweep: its runs are redone.
  o.sets.push_back("training.epochs=1");
  auto changed = PlanSweep(o);
  ASSERT_TRUE(changed.ok());
  EXPECT_FALSE(RunFinished(changed->runs[0], &why));
  EXPECT_THAT(why, HasSubstr("differs"));
}

TEST(Sweep, AFailingRunIsReportedWithItsLogAndTheOthersFinish) {
  const std::string out = Fresh("failing");
  fs::create_directories(out);
  // A stand-in scfl that fails seed 2 and runs the real one otherwise.
  const std::string wrapper = out + "/fake-scfl.sh";
  std::ofstream(wrapper) << "#!/bin/sh\ncase \" $* \" in *' --seed 2 '*) echo 'boom: seed 2 broke' >&2; exit 3 ;; esac\n"
                         << "exec " << kScfl << " \"$@\"\n";
  fs::permissions(wrapper, fs::perms::owner_all);
  SweepOptions o = Tiny(out + "/sweep");
  o.scfl_binary = wrapper;
  o.jobs = 1;
  std::ostringstream o1, e1;
  EXPECT_EQ(RunSweep(o, o1, e1), 1);
  EXPECT_THAT(o1.str(), HasSubstr("FAILED scfl-seed2-episodes=1: exit status 3; log " + out +
                                  "/sweep/logs/scfl-seed2-episodes=1.log: boom: seed 2 broke"));
  EXPECT_THAT(o1.str(), HasSubstr("2 finished (0 before this sweep), 1 failed"));
  auto plan = PlanSweep(o);
  std::string why;
  EXPECT_TRUE(RunFinished(plan->runs[0], &why));
  EXPECT_FALSE(RunFinished(plan->runs[1], &why));
  EXPECT_TRUE(RunFinished(plan->runs[2], &why));  // after the failure
  const nlohmann::json manifest = nlohmann::json::parse(Slurp(out + "/sweep/sweep.json"));
  EXPECT_EQ(manifest["last_sweep"]["failed"], 1);
}

TEST(Sweep, ASecondSweepInTheSameFolderIsRefused) {
  const std::string out = Fresh("lock");
  fs::create_directories(out);
  // Hold the lock as a running sweep would.
  const int fd = open((out + "/.lock").c_str(), O_RDWR | O_CREAT, 0644);
  ASSERT_EQ(flock(fd, LOCK_EX | LOCK_NB), 0);
  const std::string cmd = kScfl + " sweep --config " + kSmoke + " --out " + out + " --no-progress >" + out +
                          "/o.txt 2>&1";
  const int rc = std::system(cmd.c_str());
  close(fd);
  EXPECT_EQ(WEXITSTATUS(rc), 2);
  EXPECT_THAT(Slurp(out + "/o.txt"), HasSubstr("another scfl sweep is running in it"));
}

// Each document of a YAML file as JSON (for the schema validator).
nlohmann::json ToJson(const YAML::Node& n) {
  if (n.IsMap()) {
    nlohmann::json j = nlohmann::json::object();
    for (const auto& kv : n) j[kv.first.as<std::string>()] = ToJson(kv.second);
    return j;
  }
  if (n.IsSequence()) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& e : n) j.push_back(ToJson(e));
    return j;
  }
  if (n.IsNull()) return nullptr;
  // Scalars: the emitter writes ints and bools plainly; strings stay strings.
  const std::string s = n.Scalar();
  if (n.Tag() != "!") {
    if (s == "true" || s == "false") return s == "true";
    char* end = nullptr;
    const long long v = std::strtoll(s.c_str(), &end, 10);
    if (!s.empty() && *end == '\0') return v;
  }
  return s;
}

TEST(SweepK8s, WritesAnIndexedJobWithOneIndexPerRunAndTheLocalCommandLines) {
  const std::string dir = Fresh("k8s");
  SweepOptions o;
  o.config_path = "configs/paper.yaml";
  o.out_dir = "runs/paper-grid";
  o.methods = {"scfl,static_kmeans"};
  o.seeds = "1-2";
  o.grid = {"chain.*.users.num_users=40,140"};
  o.emit_k8s_dir = dir;
  o.image = "registry.example/scfl:1";
  const fs::path cwd = fs::current_path();
  fs::current_path(SCFL_SOURCE_DIR);  // the relative config path of the command line
  std::ostringstream out, err;
  const int rc = RunSweep(o, out, err);
  auto plan = PlanSweep(o);
  fs::current_path(cwd);
  ASSERT_EQ(rc, 0) << err.str();
  ASSERT_TRUE(plan.ok());
  std::vector<YAML::Node> docs = YAML::LoadAllFromFile(dir + "/job.yaml");
  ASSERT_EQ(docs.size(), 2u);
  const YAML::Node& cm = docs[0];
  const YAML::Node& job = docs[1];
  EXPECT_EQ(cm["kind"].as<std::string>(), "ConfigMap");
  EXPECT_EQ(job["kind"].as<std::string>(), "Job");
  EXPECT_EQ(job["spec"]["completionMode"].as<std::string>(), "Indexed");
  EXPECT_EQ(job["spec"]["completions"].as<int>(), 8);
  const YAML::Node c = job["spec"]["template"]["spec"]["containers"][0];
  EXPECT_EQ(c["image"].as<std::string>(), "registry.example/scfl:1");
  EXPECT_EQ(c["workingDir"].as<std::string>(), "/scfl");
  EXPECT_EQ(c["volumeMounts"][1]["mountPath"].as<std::string>(), "/scfl/configs/paper.yaml");
  EXPECT_EQ(c["volumeMounts"][2]["mountPath"].as<std::string>(), "/scfl/runs/paper-grid");
  EXPECT_EQ(cm["data"]["config.yaml"].as<std::string>(), Slurp(std::string(SCFL_SOURCE_DIR) + "/configs/paper.yaml"));
  // run.sh: index i runs plan.runs[i]'s arguments, word for word.
  const std::string script = cm["data"]["run.sh"].as<std::string>();
  for (size_t i = 0; i < plan->runs.size(); ++i) {
    std::string line = "  " + std::to_string(i) + ") id='" + plan->runs[i].id + "'; set --";
    for (const std::string& a : plan->runs[i].args) line += " '" + a + "'";
    EXPECT_THAT(script, HasSubstr(line + " ;;\n"));
  }
  std::vector<YAML::Node> pvc = YAML::LoadAllFromFile(dir + "/pvc.yaml");
  ASSERT_EQ(pvc.size(), 1u);
  EXPECT_EQ(pvc[0]["kind"].as<std::string>(), "PersistentVolumeClaim");
  EXPECT_EQ(job["spec"]["template"]["spec"]["volumes"][1]["persistentVolumeClaim"]["claimName"].as<std::string>(),
            pvc[0]["metadata"]["name"].as<std::string>());
  // run.sh is valid bash.
  std::ofstream(dir + "/run.sh") << script;
  EXPECT_EQ(std::system(("bash -n " + dir + "/run.sh").c_str()), 0);

  // The Kubernetes API schemas (npm kubernetes-models; scripts/install-deps.sh installs it where
  // npm is available). Without node or the package the check is skipped, saying so.
  const char* models = std::getenv("SCFL_K8S_MODELS");
  const std::string models_dir = models ? models : std::string(SCFL_SOURCE_DIR) + "/build/k8s-validator/node_modules";
  if (std::system("node --version >/dev/null 2>&1") != 0 || !fs::exists(models_dir + "/kubernetes-models")) {
    GTEST_SKIP() << "no node or no kubernetes-models under " << models_dir
                 << ": the manifests were not validated against the Kubernetes API schemas";
  }
  nlohmann::json all = nlohmann::json::array();
  for (const auto& d : docs) all.push_back(ToJson(d));
  all.push_back(ToJson(pvc[0]));
  std::ofstream(dir + "/manifests.json") << all.dump();
  const std::string cmd = "node " + std::string(SCFL_SOURCE_DIR) + "/tests/scripts/validate_k8s.mjs " + models_dir +
                          " " + dir + "/manifests.json > " + dir + "/validate.txt 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << Slurp(dir + "/validate.txt");
  EXPECT_THAT(Slurp(dir + "/validate.txt"), HasSubstr("3 manifests valid"));
  // The validator does reject a wrong manifest (so the check above can fail).
  all[1]["spec"]["completions"] = "eight";
  std::ofstream(dir + "/bad.json") << all.dump();
  const std::string bad = "node " + std::string(SCFL_SOURCE_DIR) + "/tests/scripts/validate_k8s.mjs " + models_dir +
                          " " + dir + "/bad.json > " + dir + "/bad.txt 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  EXPECT_THAT(Slurp(dir + "/bad.txt"), HasSubstr("completions"));
}

}  // namespace
}  // namespace scfl::cli
