// `scfl run`'s front end (issue 21 item 6): bad input refused naming the flag or the key and
// nothing written, an error blamed on its source (the file or the --set override, each named
// once), the resume hint of a run stopped by Ctrl-C, the evaluation commands' names and aliases.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cli/interrupt_hint.h"
#include "core/experiment/method.h"

namespace scfl::cli {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;

const std::string kScfl = std::string(SCFL_BIN_DIR) + "/scfl";
const std::string kSmoke = std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml";

std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Fresh(const std::string& name) {
  const std::string d = ::testing::TempDir() + "/scfl_runcli_" + std::to_string(getpid()) + "_" + name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

struct Result {
  int code;
  std::string out, err;
};

Result Scfl(const std::string& args) {
  static int calls = 0;
  const std::string stem = ::testing::TempDir() + "/scfl_runcli_" + std::to_string(getpid()) + "_" +
                           std::to_string(++calls);
  const int status = std::system((kScfl + " " + args + " >" + stem + ".out 2>" + stem + ".err").c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, Slurp(stem + ".out"), Slurp(stem + ".err")};
}

size_t Count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

// Refused with exit 2, one line on stderr saying `says`, nothing on stdout, no run folder.
void ExpectRefused(const std::string& args, const std::string& out_dir, const std::string& says) {
  const Result r = Scfl(args + " --out " + out_dir);
  EXPECT_EQ(r.code, 2) << args << "\n" << r.out << r.err;
  EXPECT_THAT(r.err, HasSubstr(says)) << args;
  EXPECT_EQ(Count(r.err, "\n"), 1u) << "one line: " << r.err;
  EXPECT_EQ(r.out, "") << args;
  EXPECT_FALSE(fs::exists(out_dir)) << args << ": nothing may be written";
}

TEST(RunCli, ANegativeSeedIsRefusedNamingTheFlag) {
  const std::string d = Fresh("seed");
  // CLI11 alone turned "-1" into 18446744073709551615 and the run went ahead.
  ExpectRefused("run --config " + kSmoke + " --seed -1", d + "/a",
                "scfl run: --seed: expected an unsigned integer (0 to 18446744073709551615), got -1");
  ExpectRefused("run --config " + kSmoke + " --seed=-1", d + "/b", "--seed: expected an unsigned integer");
  ExpectRefused("run --config " + kSmoke + " --seed 18446744073709551616", d + "/c",
                "--seed: expected an unsigned integer");
  const Result demo = Scfl("demo --seed -3");
  EXPECT_EQ(demo.code, 2);
  EXPECT_THAT(demo.err, HasSubstr("--seed: expected an unsigned integer"));
}

TEST(RunCli, APhaseOfZeroEpisodesIsRefusedNamingTheKey) {
  const std::string d = Fresh("episodes");
  // It was accepted and the Urban phase silently left out of the chain.
  ExpectRefused("run --config " + kSmoke + " --set chain.0.episodes=0", d + "/a",
                "scfl run: --set chain.0.episodes=0: chain.0.episodes: must be > 0 (got 0; a phase of 0 "
                "episodes would be left out of the run)");
  ExpectRefused("run --config " + kSmoke + " --set chain.2.episodes=-1", d + "/b",
                "scfl run: --set chain.2.episodes=-1: chain.2.episodes: must be");
  // A file's own phase of 0 episodes is the file's.
  std::ofstream(d + "/zero.yaml") << "chain:\n  - {preset: urban, episodes: 0}\n  - {preset: rural, episodes: 2}\n";
  ExpectRefused("run --config " + d + "/zero.yaml", d + "/c",
                "scfl run: " + d + "/zero.yaml: chain.0.episodes: must be > 0 (got 0;");
}

TEST(RunCli, AnOverrideErrorNamesTheOverrideAndNotTheFile) {
  const std::string d = Fresh("blame");
  for (const auto& [set, says] : std::vector<std::pair<std::string, std::string>>{
           {"run.seed=-1", "scfl run: --set run.seed=-1: run.seed: expected an unsigned integer, got -1"},
           {"training.epochs=abc", "scfl run: --set training.epochs=abc: training.epochs: expected an integer"},
           {"nonexist.key=1", "scfl run: --set nonexist.key=1: nonexist: unknown key"},
           {"'chain=[{preset: urbanx}]'", "scfl run: --set chain=[{preset: urbanx}]: chain.0.preset: unknown preset"}}) {
    const Result r = Scfl("run --config " + kSmoke + " --set " + set + " --out " + d + "/x");
    EXPECT_EQ(r.code, 2) << set;
    EXPECT_THAT(r.err, StartsWith(says)) << set;
    EXPECT_THAT(r.err, Not(HasSubstr("smoke.yaml"))) << set << ": the file is not to blame: " << r.err;
  }
  // The file's own bad value is the file's: named once, no --set blamed.
  std::ofstream(d + "/bad.yaml") << "training:\n  epochs: 0\n";
  const Result own = Scfl("run --config " + d + "/bad.yaml --set env.horizon=5 --out " + d + "/y");
  EXPECT_EQ(own.code, 2);
  EXPECT_THAT(own.err, StartsWith("scfl run: " + d + "/bad.yaml: training.epochs: must be > 0 (got 0)"));
  EXPECT_EQ(Count(own.err, "bad.yaml"), 1u) << own.err;
  EXPECT_THAT(own.err, Not(HasSubstr("--set")));
  // --method gets the nearest name.
  const Result m = Scfl("run --config " + kSmoke + " --method scfll --out " + d + "/z");
  EXPECT_EQ(m.code, 2);
  EXPECT_THAT(m.err, HasSubstr("--method scfll: expected one of scfl, "));
  EXPECT_THAT(m.err, HasSubstr("(did you mean scfl?)"));
}

TEST(RunCli, AMissingConfigFileIsNamedOnce) {
  const std::string d = Fresh("missing");
  const std::string path = d + "/no-such.yaml";
  const Result r = Scfl("run --config " + path + " --out " + d + "/x");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "scfl run: " + path + ": cannot read the config file\n");
  EXPECT_EQ(Count(r.err, path), 1u) << r.err;
}

TEST(RunCli, TheResumeCommandKeepsTheTransportAndDropsWhatDefinesTheRun) {
  const char* argv[] = {"build/bin/scfl", "run",      "--config",       "configs/quick.yaml", "--seed",
                        "3",              "--set",    "env.horizon=50", "--set=training.epochs=2",
                        "--mode",         "distributed", "--insecure",  "--overwrite",       "--out",
                        "runs/my run",    "--no-progress"};
  EXPECT_EQ(ResumeCommand(16, argv, "runs/my run"),
            "build/bin/scfl run --mode distributed --insecure --no-progress --resume 'runs/my run'");
}

// Starts scfl with `args`, stdout and stderr into files; returns its pid.
pid_t Start(const std::vector<std::string>& args, const std::string& out, const std::string& err) {
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> argv;
    std::vector<std::string> copy = args;
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (!freopen(out.c_str(), "w", stdout) || !freopen(err.c_str(), "w", stderr)) _exit(126);
    signal(SIGINT, SIG_DFL);
    execv(copy[0].c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

int DataRows(const std::string& csv) {
  std::ifstream in(csv);
  std::string line;
  int n = -1;
  while (std::getline(in, line)) n += line.empty() ? 0 : 1;
  return n;
}

TEST(RunCli, CtrlCPrintsTheCommandThatResumesTheRun) {
  const std::string d = Fresh("sigint");
  const std::string run = d + "/run";
  // quick.yaml with short episodes: 75 episodes, a second or two.
  const pid_t pid = Start({kScfl, "run", "--config", std::string(SCFL_SOURCE_DIR) + "/configs/quick.yaml",
                           "--set", "env.horizon=40", "--out", run, "--no-progress"},
                          d + "/out.txt", d + "/err.txt");
  ASSERT_GT(pid, 0);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (DataRows(run + "/episodes.csv") < 3 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_GE(DataRows(run + "/episodes.csv"), 3);
  kill(pid, SIGINT);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  const int rows = DataRows(run + "/episodes.csv");
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0 && rows == 75) {
    GTEST_SKIP() << "the run finished before the signal arrived";
  }
  // It still dies of the signal (a shell's 130), and now says how to resume.
  ASSERT_TRUE(WIFSIGNALED(status)) << Slurp(d + "/err.txt");
  EXPECT_EQ(WTERMSIG(status), SIGINT);
  const std::string err = Slurp(d + "/err.txt");
  const std::string command = kScfl + " run --no-progress --resume " + run;
  EXPECT_EQ(err, "scfl run: interrupted; resume with: " + command + "\n");
  // The command it prints resumes the run to its end.
  const int rc = std::system((command + " >" + d + "/resume.txt 2>&1").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 0) << Slurp(d + "/resume.txt");
  EXPECT_EQ(DataRows(run + "/episodes.csv"), 75);
}

TEST(RunCli, TheTwoEvaluationsHaveNamesThatSayWhatTheyTakeAndTheOldNamesStillWork) {
  const Result help = Scfl("--help");
  EXPECT_EQ(help.code, 0);
  EXPECT_THAT(help.out, HasSubstr("eval-run"));
  EXPECT_THAT(help.out, HasSubstr("Old name: eval (still accepted)"));
  EXPECT_THAT(help.out, HasSubstr("eval-scenario"));
  EXPECT_THAT(help.out, HasSubstr("Old name: evaluate (still accepted)"));
  for (const char* name : {"eval-run", "eval"}) {
    const Result r = Scfl(std::string(name) + " --help");
    EXPECT_EQ(r.code, 0) << name;
    EXPECT_THAT(r.out, HasSubstr("--run")) << name;
  }
  const std::string scenario =
      std::string(SCFL_SOURCE_DIR) + "/configs/examples/" +
      fs::directory_iterator(std::string(SCFL_SOURCE_DIR) + "/configs/examples")->path().filename().string();
  const Result a = Scfl("eval-scenario --scenario " + scenario);
  const Result b = Scfl("evaluate --scenario " + scenario);
  EXPECT_EQ(a.code, 0) << a.err;
  EXPECT_EQ(a.out, b.out);
  EXPECT_THAT(Scfl("eval-scenario --scenario /nonexistent.json").err,
              StartsWith("scfl eval-scenario: cannot open scenario file"));
}

TEST(RunCli, MethodHelpListsTheMethods) {
  const Result r = Scfl("run --help");
  EXPECT_EQ(r.code, 0);
  std::string flat = r.out;  // CLI11 wraps long help lines
  for (char& c : flat) c = c == '\n' ? ' ' : c;
  std::string squeezed;
  for (char c : flat) {
    if (!(c == ' ' && !squeezed.empty() && squeezed.back() == ' ')) squeezed += c;
  }
  std::string list;
  for (const std::string& m : experiment::MethodNames()) list += (list.empty() ? "" : ", ") + m;
  EXPECT_THAT(squeezed, HasSubstr("Method: " + list));
  const Result s = Scfl("sweep --help");
  EXPECT_THAT(s.out, HasSubstr("fed_maddpg"));
}

}  // namespace
}  // namespace scfl::cli
