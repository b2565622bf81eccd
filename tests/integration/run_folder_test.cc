// Run folders that lose nothing, as a user (or a crash) meets them: `scfl run` into a folder that
// holds a run is refused and the folder is unchanged; --overwrite replaces it; a kill -9 of an
// embedded run at random instants followed by `scfl run --resume` gives the files of an
// uninterrupted run byte for byte; an empty or folder --config is refused by scfl and by every
// service binary.
#include <signal.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <iostream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "core/experiment/resume.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using namespace testing_util;
namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;

const char* const kLogs[] = {"episodes.csv", "rounds.jsonl", "evaluations.csv"};

std::vector<std::string> ScflRun(const std::string& out, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> a = {Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"),
                                "--out", out, "--no-progress"};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

// Every file of `dir` (relative path -> bytes).
std::map<std::string, std::string> Snapshot(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = ReadFile(e.path());
  }
  return files;
}

TEST(RunFolderTest, AFolderThatHoldsARunIsRefusedAndUnchanged) {
  const std::string dir = TempDir("holds_run");
  std::string out, err;
  ASSERT_EQ(RunToEnd(ScflRun(dir + "/run"), dir, &out, &err), 0) << err;
  const auto before = Snapshot(dir + "/run");
  ASSERT_TRUE(before.count("episodes.csv"));
  // The same command again, another method, a busy folder from a crashed start: all refused.
  for (const std::vector<std::string>& extra :
       {std::vector<std::string>{}, std::vector<std::string>{"--method", "fed_mappo"}}) {
    EXPECT_EQ(RunToEnd(ScflRun(dir + "/run", extra), dir, &out, &err), 2);
    EXPECT_THAT(err, HasSubstr("--out " + dir + "/run already holds a run"));
    EXPECT_THAT(err, HasSubstr("--resume"));
    EXPECT_THAT(err, HasSubstr("--overwrite"));
    EXPECT_EQ(Snapshot(dir + "/run"), before);
  }
  // --overwrite replaces it (another method's rows).
  ASSERT_EQ(RunToEnd(ScflRun(dir + "/run", {"--method", "fed_mappo", "--overwrite"}), dir, &out, &err),
            0)
      << err;
  EXPECT_THAT(ReadFile(dir + "/run/episodes.csv"), HasSubstr("\nfed_mappo,"));
  EXPECT_THAT(ReadFile(dir + "/run/episodes.csv"), ::testing::Not(HasSubstr("\nscfl,")));
  // --resume and --overwrite together, --resume of a folder with no run: refused, nothing written.
  EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/run", "--overwrite"}, dir, &out, &err),
            2);
  EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/none"}, dir, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("holds no run to resume"));
  EXPECT_FALSE(fs::exists(dir + "/none"));
  // A resume with another config than the run's is refused.
  EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/run", "--config",
                      Source("configs/smoke.yaml"), "--set", "training.epochs=3"},
                     dir, &out, &err),
            2);
  EXPECT_THAT(err, HasSubstr("differs from the run's config.yaml"));
  // A finished run resumed: nothing to do.
  EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/run"}, dir, &out, &err), 0);
  EXPECT_THAT(out, HasSubstr("is complete"));
}

// kill -9 at several random instants of the run (drawn over a reference run's duration with a
// fixed seed), then --resume: the logs equal the uninterrupted run's byte for byte.
TEST(RunFolderTest, KillNineAtRandomInstantsThenResumeGivesTheSameFiles) {
  for (const std::string method : {"scfl", "fed_maddpg"}) {
    SCOPED_TRACE(method);
    const std::string dir = TempDir("kill_" + method);
    std::string out, err;
    const Clock::time_point t0 = Clock::now();
    ASSERT_EQ(RunToEnd(ScflRun(dir + "/ref", {"--method", method}), dir, &out, &err), 0) << err;
    const double full_s = std::chrono::duration<double>(Clock::now() - t0).count();
    std::mt19937 gen(method == "scfl" ? 10 : 11);
    std::uniform_real_distribution<double> when(0.05 * full_s, 0.95 * full_s);
    int killed_mid_run = 0;
    for (int k = 0; k < 3; ++k) {
      const double at = when(gen);
      SCOPED_TRACE("killed at " + std::to_string(at) + " s of " + std::to_string(full_s));
      std::cout << method << ": kill -9 at " << at << " s of a " << full_s << " s run\n";
      const std::string run = dir + "/run" + std::to_string(k);
      {
        Child c(ScflRun(run, {"--method", method}), dir + "/k.out", dir + "/k.err");
        std::this_thread::sleep_for(std::chrono::duration<double>(at));
        if (kill(c.pid(), SIGKILL) == 0 && c.Wait(std::chrono::seconds(10)) == 128 + SIGKILL) {
          ++killed_mid_run;
        }
      }
      if (!fs::exists(run + "/config.yaml")) {
        // Killed before the folder was written: a plain run starts it.
        ASSERT_EQ(RunToEnd(ScflRun(run, {"--method", method}), dir, &out, &err), 0) << err;
      } else {
        ASSERT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", run, "--no-progress"}, dir, &out, &err),
                  0)
            << err;
      }
      for (const char* log : kLogs) {
        EXPECT_EQ(ReadFile(run + "/" + log), ReadFile(dir + "/ref/" + log)) << log;
      }
      for (const char* ckpt : {"urban", "suburban", "rural"}) {
        EXPECT_EQ(ReadFile(run + "/checkpoints/" + ckpt + ".ckpt"),
                  ReadFile(dir + "/ref/checkpoints/" + ckpt + ".ckpt"));
      }
    }
    EXPECT_GE(killed_mid_run, 2);  // the instants fall inside the run
  }
}

// The replay log files of a run folder (replay.<g>.log).
std::vector<std::string> ReplayLogs(const std::string& dir) {
  std::vector<std::string> logs;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("replay.", 0) == 0 && name.ends_with(".log")) logs.push_back(e.path().string());
  }
  return logs;
}

// Fed-MADDPG's replay log (core/experiment/resume.h) with a buffer of 30 transitions that wraps
// 20 times and a log that starts new generations: a run killed after its 12th row, whose replay log
// then gets bytes past the state's length (what a run killed after appending writes), resumes to
// the uninterrupted run's files; a log cut short is refused naming the file.
TEST(RunFolderTest, FedMaddpgReplayLogIsCutBackOnResumeAndAShortOneIsRefused) {
  const std::string dir = TempDir("replay_log");
  const std::vector<std::string> args = {
      "--method", "fed_maddpg", "--set", "maddpg.replay_capacity=30", "--set",
      "chain.0.episodes=10", "--set", "chain.1.episodes=10", "--set", "chain.2.episodes=10"};
  std::string out, err;
  ASSERT_EQ(RunToEnd(ScflRun(dir + "/ref", args), dir, &out, &err), 0) << err;
  ASSERT_EQ(ReplayLogs(dir + "/ref").size(), 1u);  // the older generations are removed
  EXPECT_FALSE(fs::exists(dir + "/ref/replay.0.log"));
  // The state holds the planner without its transitions (the networks: ~1.7 MB).
  EXPECT_LT(fs::file_size(dir + "/ref/checkpoints/resume.state"),
            fs::file_size(dir + "/ref/checkpoints/urban.ckpt"));
  // Killed once it has written 12 rows (polled), or at its end if it is faster than the polling.
  auto killed_run = [&](const std::string& run) {
    Child c(ScflRun(run, args), dir + "/k.out", dir + "/k.err");
    const Clock::time_point until = Clock::now() + std::chrono::seconds(60);
    while (Clock::now() < until) {
      const std::string rows = fs::exists(run + "/episodes.csv") ? ReadFile(run + "/episodes.csv") : "";
      if (std::count(rows.begin(), rows.end(), '\n') >= 13) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const bool mid_run = kill(c.pid(), SIGKILL) == 0 && c.Wait(std::chrono::seconds(10)) == 128 + SIGKILL;
    std::cout << run << (mid_run ? ": killed mid-run\n" : ": finished before the kill\n");
    return mid_run;
  };
  const bool mid_run = killed_run(dir + "/run");
  ASSERT_TRUE(fs::exists(dir + "/run/checkpoints/resume.state"));
  for (const std::string& log : ReplayLogs(dir + "/run")) {
    std::ofstream(log, std::ios::binary | std::ios::app) << std::string(5000, '\x7f');
  }
  if (mid_run) {
    ASSERT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/run", "--no-progress"}, dir, &out, &err), 0)
        << err;
  }
  for (const char* log : kLogs) {
    EXPECT_EQ(ReadFile(dir + "/run/" + log), ReadFile(dir + "/ref/" + log)) << log;
  }
  for (const char* ckpt : {"urban", "suburban", "rural"}) {
    EXPECT_EQ(ReadFile(dir + "/run/checkpoints/" + ckpt + ".ckpt"),
              ReadFile(dir + "/ref/checkpoints/" + ckpt + ".ckpt"));
  }
  // The last state and its log (cut back, then continued) give the uninterrupted run's planner.
  absl::StatusOr<experiment::ResumeState> ref_state = experiment::ParseResumeState(
      ReadFile(dir + "/ref/" + experiment::kResumeStateFile), dir + "/ref");
  absl::StatusOr<experiment::ResumeState> run_state = experiment::ParseResumeState(
      ReadFile(dir + "/run/" + experiment::kResumeStateFile), dir + "/run");
  ASSERT_TRUE(ref_state.ok()) << ref_state.status();
  ASSERT_TRUE(run_state.ok()) << run_state.status();
  EXPECT_TRUE(ref_state->replay_log.has_value());
  EXPECT_TRUE(run_state->components == ref_state->components);
  // A log cut short: refused, naming it, and the run folder's logs are left as they are.
  if (killed_run(dir + "/short")) {
    const std::string rows = ReadFile(dir + "/short/episodes.csv");
    for (const std::string& log : ReplayLogs(dir + "/short")) fs::resize_file(log, 100);
    EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/short", "--no-progress"}, dir, &out, &err),
              2);
    EXPECT_THAT(err, HasSubstr(dir + "/short/replay."));
    EXPECT_THAT(err, HasSubstr("fewer than"));
    EXPECT_EQ(ReadFile(dir + "/short/episodes.csv"), rows);
  }
}

TEST(RunFolderTest, AnEmptyOrFolderConfigIsRefusedByScflAndEveryService) {
  const std::string dir = TempDir("empty_config");
  WriteFile(dir + "/empty.yaml", "");
  std::string out, err;
  for (const std::string& config : {dir + "/empty.yaml", dir}) {
    EXPECT_EQ(RunToEnd({Bin("scfl"), "run", "--config", config, "--out", dir + "/run"}, dir, &out,
                       &err),
              2);
    EXPECT_THAT(err, HasSubstr(config));
    EXPECT_FALSE(fs::exists(dir + "/run"));
    for (const char* service : {"scfl-env", "scfl-federation", "scfl-learner"}) {
      EXPECT_EQ(RunToEnd({Bin(service), "--insecure", "--config", config}, dir, &out, &err), 2) << service;
      EXPECT_THAT(err, ::testing::AnyOf(HasSubstr("the config file is empty"),
                                        HasSubstr("is a directory")))
          << service;
    }
  }
}

}  // namespace
}  // namespace scfl
