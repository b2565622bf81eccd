// Resume: a run stopped after any episode and continued from its saved state (EmbeddedRun::
// SaveState / RestoreState, LoopStart) writes exactly the rows, rounds and task-end checkpoints of
// an uninterrupted run, for every method of the registry; and the resume state's own format.
#include "core/experiment/resume.h"

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/experiment/config.h"
#include "core/experiment/embedded.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

using ::testing::HasSubstr;

RunConfig Smoke(const std::string& method) {
  absl::StatusOr<RunConfig> c = LoadRunConfig(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml",
                                              {"run.method=" + method});
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

// What a run writes: its episode and round lines, and its task-end checkpoints.
struct Output {
  std::vector<std::string> lines;  // episodes, rounds and task ends, in the order written
  int64_t steps = 0;
};

LoopHooks Recording(const RunConfig& c, Output* out, int stop_after = -1) {
  LoopHooks hooks;
  hooks.on_episode = [out, stop_after](const EpisodeRow& row) -> absl::Status {
    out->lines.push_back("E " + EpisodeCsvLine(row));
    if (row.episode == stop_after) return absl::CancelledError("stopped");
    return absl::OkStatus();
  };
  hooks.on_round = [out, c](int episode, const std::string& phase,
                            const RoundSummary& r) -> absl::Status {
    out->lines.push_back("R " + RoundJsonLine(c.method, c.seed, episode, phase, r));
    return absl::OkStatus();
  };
  hooks.on_task_end = [out](const std::string& task, const TaskEndSummary*,
                            const std::string& ckpt) -> absl::Status {
    out->lines.push_back("T " + task + " " + std::to_string(std::hash<std::string>()(ckpt)) + " " +
                         std::to_string(ckpt.size()));
    return absl::OkStatus();
  };
  hooks.on_step = [out](int, int) { ++out->steps; };
  return hooks;
}

std::unique_ptr<EmbeddedRun> Make(const RunConfig& c) {
  absl::StatusOr<MethodSpec> m = FindMethod(c.method);
  EXPECT_TRUE(m.ok());
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> run = EmbeddedRun::Create(c.run, *m);
  EXPECT_TRUE(run.ok()) << run.status();
  return *std::move(run);
}

class ResumeEveryMethod : public ::testing::TestWithParam<std::string> {};

TEST_P(ResumeEveryMethod, StoppedAfterAnyEpisodeAndResumedEqualsTheUninterruptedRun) {
  const RunConfig c = Smoke(GetParam());
  Output full;
  ASSERT_TRUE(Make(c)->Run(Recording(c, &full)).ok());
  ASSERT_GT(full.lines.size(), 6u);
  const int total = c.run.chain.total_episodes();
  // After a phase's first episode (mid-task), after a task end, and after the next task's first.
  for (int stop : {0, 1, 2, total - 2}) {
    SCOPED_TRACE("stopped after episode " + std::to_string(stop));
    Output out;
    std::string state;
    {
      std::unique_ptr<EmbeddedRun> first = Make(c);
      const absl::Status s = first->Run(Recording(c, &out, stop));
      ASSERT_EQ(s.code(), absl::StatusCode::kCancelled) << s;
      absl::StatusOr<std::string> saved = first->SaveState();
      ASSERT_TRUE(saved.ok()) << saved.status();
      state = *std::move(saved);
    }
    // A fresh process's objects, restored: the rest of the chain.
    std::unique_ptr<EmbeddedRun> second = Make(c);
    ASSERT_TRUE(second->RestoreState(state).ok());
    const int64_t steps = out.steps;
    ASSERT_TRUE(second->Run(Recording(c, &out), LoopStart{stop + 1, steps}).ok());
    EXPECT_EQ(out.lines, full.lines);
    // The restored run's own state equals the uninterrupted run's at the chain's end.
    EXPECT_EQ(out.steps, full.steps);
  }
}

INSTANTIATE_TEST_SUITE_P(AllMethods, ResumeEveryMethod, ::testing::ValuesIn(MethodNames()),
                         [](const auto& info) { return info.param; });

TEST(ResumeTest, TheMethodListCoversTheElevenMethods) {
  EXPECT_EQ(MethodNames().size(), 11u);
}

TEST(ResumeTest, RestoreRefusesAnotherMethodsStateAndGarbage) {
  const RunConfig scfl = Smoke("scfl");
  const RunConfig maddpg = Smoke("fed_maddpg");
  absl::StatusOr<std::string> mappo_state = Make(scfl)->SaveState();
  ASSERT_TRUE(mappo_state.ok());
  std::unique_ptr<EmbeddedRun> planner_run = Make(maddpg);
  const std::string before = *planner_run->SaveState();
  absl::Status s = planner_run->RestoreState(*mappo_state);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("agents"));
  EXPECT_EQ(*planner_run->SaveState(), before);  // unchanged
  EXPECT_EQ(planner_run->RestoreState("garbage").code(), absl::StatusCode::kInvalidArgument);
  std::string truncated = *mappo_state;
  truncated.resize(truncated.size() / 2);
  EXPECT_EQ(Make(scfl)->RestoreState(truncated).code(), absl::StatusCode::kInvalidArgument);
}

TEST(ResumeTest, StateRoundTripsAndRefusesMalformedBytes) {
  ResumeState s{.next_episode = 3,
                .steps_done = 60,
                .logs = {.episodes = 100, .rounds = 2000, .evaluations = 300},
                .config_yaml = "run: {}\n",
                .components = std::string("\0\1\2", 3)};
  const std::string bytes = SerializeResumeState(s);
  absl::StatusOr<ResumeState> back = ParseResumeState(bytes);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->next_episode, 3);
  EXPECT_EQ(back->steps_done, 60);
  EXPECT_EQ(back->logs.rounds, 2000);
  EXPECT_EQ(back->config_yaml, s.config_yaml);
  EXPECT_EQ(back->components, s.components);
  EXPECT_THAT(ParseResumeState(bytes + "x").status().message(), HasSubstr("trailing"));
  EXPECT_FALSE(ParseResumeState(bytes.substr(0, bytes.size() - 1)).ok());
  EXPECT_FALSE(ParseResumeState("").ok());
  s.steps_done = -1;
  EXPECT_THAT(ParseResumeState(SerializeResumeState(s)).status().message(), HasSubstr("negative"));
}

TEST(ResumeTest, HoldsRunSeesAnyPartOfARun) {
  const std::string dir = ::testing::TempDir() + "/scfl_holds_run";
  std::filesystem::remove_all(dir);
  EXPECT_FALSE(HoldsRun(dir));  // missing
  std::filesystem::create_directories(dir);
  EXPECT_FALSE(HoldsRun(dir));  // empty
  std::ofstream(dir + "/notes.txt") << "mine";
  EXPECT_FALSE(HoldsRun(dir));  // not a run's file
  std::ofstream(dir + "/rounds.jsonl") << "";
  std::string what;
  EXPECT_TRUE(HoldsRun(dir, &what));
  EXPECT_EQ(what, "rounds.jsonl");
}

// The run folder reopened at recorded lengths continues the logs from there.
TEST(ResumeTest, ReopenCutsTheLogsBackAndRefusesShortOnes) {
  const std::string dir = ::testing::TempDir() + "/scfl_reopen";
  std::filesystem::remove_all(dir);
  const RunConfig c = Smoke("scfl");
  LogLengths at;
  {
    absl::StatusOr<RunFolder> f = RunFolder::Create(dir, c);
    ASSERT_TRUE(f.ok()) << f.status();
    EpisodeRow row;
    row.method = "scfl";
    ASSERT_TRUE(f->AppendEpisode(row).ok());
    ASSERT_TRUE(f->Sync().ok());
    at = f->lengths();
    row.episode = 1;
    ASSERT_TRUE(f->AppendEpisode(row).ok());  // written after the state: redone on resume
  }
  const std::string header = EpisodesCsvHeader() + "\n";
  EXPECT_EQ(at.episodes, static_cast<int64_t>(header.size() + EpisodeCsvLine(EpisodeRow{.method = "scfl"}).size() + 1));
  LogLengths too_long = at;
  too_long.rounds = 1 << 20;
  absl::StatusOr<RunFolder> refused = RunFolder::Reopen(dir, c, too_long);
  EXPECT_THAT(refused.status().message(), HasSubstr("rounds.jsonl"));
  EXPECT_GT(std::filesystem::file_size(dir + "/episodes.csv"), static_cast<uintmax_t>(at.episodes));
  absl::StatusOr<RunFolder> f = RunFolder::Reopen(dir, c, at);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(std::filesystem::file_size(dir + "/episodes.csv"), static_cast<uintmax_t>(at.episodes));
}

}  // namespace
}  // namespace scfl::experiment
