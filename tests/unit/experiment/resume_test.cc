// Resume: a run stopped after any episode and continued from its saved state (EmbeddedRun::
// SaveState / RestoreState, LoopStart) writes exactly the rows, rounds and task-end checkpoints of
// an uninterrupted run, for every method of the registry; and the resume state's own format.
#include "core/experiment/resume.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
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

// Fed-MADDPG's replay log (resume.h): a smoke run whose buffer of 30 transitions wraps four times
// (120 transitions), so that the log starts new generations (at 60 records) too.
RunConfig SmallReplay() {
  absl::StatusOr<RunConfig> c = LoadRunConfig(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml",
                                              {"run.method=fed_maddpg",
                                               "maddpg.replay_capacity=30"});
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

// A run folder's replay logs kept in memory, as scfl run's on_episode writes them.
struct ReplayLogs {
  std::optional<ReplayLogPosition> at;
  std::map<int64_t, std::string> files;  // generation -> bytes
  // The resume state's bytes after `episode` (next_episode = episode + 1).
  std::string state;
  absl::Status Save(const EmbeddedRun& run, int episode) {
    EmbeddedRun::ReplayLogUpdate update;
    absl::StatusOr<std::string> c = run.SaveState(&at, &update);
    if (!c.ok()) return c.status();
    if (update.start) files[at->generation] = update.bytes;
    else files[at->generation] += update.bytes;
    state = SerializeResumeState(ResumeState{.next_episode = episode + 1, .components = *c});
    return absl::OkStatus();
  }
  // Writes the files into `dir` (emptied first).
  void Write(const std::string& dir) const {
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    for (const auto& [g, bytes] : files) std::ofstream(dir + "/" + ReplayLogFile(g), std::ios::binary) << bytes;
  }
};

TEST(ReplayLogTest, TheLoggedStateAndItsLogGiveTheFullStateAfterEveryEpisode) {
  const RunConfig c = SmallReplay();
  const std::string dir = ::testing::TempDir() + "/scfl_replay_log";
  std::unique_ptr<EmbeddedRun> run = Make(c);
  ReplayLogs logs;
  std::set<int64_t> generations;
  int checked = 0;
  LoopHooks hooks;
  hooks.on_episode = [&](const EpisodeRow& row) -> absl::Status {
    if (absl::Status s = logs.Save(*run, row.episode); !s.ok()) return s;
    generations.insert(logs.at->generation);
    EXPECT_LT(logs.at->records, 60);  // a new generation at twice the capacity
    // The state's components are the planner without its transitions: small.
    absl::StatusOr<ResumeState> plain = ParseResumeState(logs.state);
    EXPECT_TRUE(plain.ok());
    absl::StatusOr<std::string> full = run->SaveState();
    EXPECT_TRUE(full.ok());
    EXPECT_LT(plain->components.size(), full->size());
    logs.Write(dir);
    absl::StatusOr<ResumeState> back = ParseResumeState(logs.state, dir);
    EXPECT_TRUE(back.ok()) << back.status();
    if (!back.ok()) return back.status();
    EXPECT_EQ(back->components, *full) << "after episode " << row.episode;
    EXPECT_EQ(back->logs.replay, static_cast<int64_t>(logs.files[logs.at->generation].size()));
    EXPECT_EQ(back->replay_log->records, logs.at->records);
    // Records appended after the state (a run killed later) are not read.
    std::ofstream(dir + "/" + ReplayLogFile(logs.at->generation), std::ios::binary | std::ios::app)
        << std::string(1000, 'x');
    absl::StatusOr<ResumeState> longer = ParseResumeState(logs.state, dir);
    EXPECT_TRUE(longer.ok() && longer->components == *full);
    ++checked;
    return absl::OkStatus();
  };
  ASSERT_TRUE(run->Run(hooks).ok());
  EXPECT_EQ(checked, c.run.chain.total_episodes());
  EXPECT_GE(generations.size(), 2u);
}

// Stopped after an episode, resumed from the logged state and its log cut back, the run goes on
// as the uninterrupted one, its own logged states and log included.
TEST(ReplayLogTest, AResumedRunContinuesTheLogAndEndsInTheUninterruptedState) {
  const RunConfig c = SmallReplay();
  const std::string dir = ::testing::TempDir() + "/scfl_replay_resume";
  Output full;
  std::string final_state;
  std::vector<ReplayLogPosition> positions;  // the uninterrupted run's log after each episode
  {
    std::unique_ptr<EmbeddedRun> run = Make(c);
    ReplayLogs logs;
    LoopHooks hooks = Recording(c, &full);
    auto record = hooks.on_episode;
    hooks.on_episode = [&, record](const EpisodeRow& row) -> absl::Status {
      if (absl::Status s = logs.Save(*run, row.episode); !s.ok()) return s;
      positions.push_back(*logs.at);
      return record(row);
    };
    ASSERT_TRUE(run->Run(hooks).ok());
    final_state = *run->SaveState();
  }
  const int total = c.run.chain.total_episodes();
  for (int stop : {0, 2, 3, total - 2}) {
    SCOPED_TRACE("stopped after episode " + std::to_string(stop));
    Output out;
    ReplayLogs logs;
    {
      std::unique_ptr<EmbeddedRun> first = Make(c);
      LoopHooks hooks = Recording(c, &out, stop);
      auto record = hooks.on_episode;
      hooks.on_episode = [&, record](const EpisodeRow& row) -> absl::Status {
        if (absl::Status s = logs.Save(*first, row.episode); !s.ok()) return s;
        return record(row);
      };
      ASSERT_EQ(first->Run(hooks).code(), absl::StatusCode::kCancelled);
    }
    logs.Write(dir);
    absl::StatusOr<ResumeState> state = ParseResumeState(logs.state, dir);
    ASSERT_TRUE(state.ok()) << state.status();
    std::unique_ptr<EmbeddedRun> second = Make(c);
    ASSERT_TRUE(second->RestoreState(state->components).ok());
    ReplayLogs more;
    more.at = state->replay_log;
    more.files = logs.files;
    LoopHooks hooks = Recording(c, &out);
    auto record = hooks.on_episode;
    hooks.on_episode = [&, record](const EpisodeRow& row) -> absl::Status {
      if (absl::Status s = more.Save(*second, row.episode); !s.ok()) return s;
      // The resumed run continues the log: the same generations and records as the
      // uninterrupted run's (only the planner's numbering of its transitions may differ).
      EXPECT_EQ(more.at->generation, positions[row.episode].generation) << row.episode;
      EXPECT_EQ(more.at->records, positions[row.episode].records) << row.episode;
      return record(row);
    };
    ASSERT_TRUE(second->Run(hooks, LoopStart{stop + 1, out.steps}).ok());
    EXPECT_EQ(out.lines, full.lines);
    EXPECT_EQ(*second->SaveState(), final_state);
    more.Write(dir);
    absl::StatusOr<ResumeState> end = ParseResumeState(more.state, dir);
    ASSERT_TRUE(end.ok()) << end.status();
    EXPECT_EQ(end->components, final_state);
  }
}

TEST(ReplayLogTest, AMissingShortOrMalformedLogIsRefusedNamingTheFile) {
  const RunConfig c = SmallReplay();
  const std::string dir = ::testing::TempDir() + "/scfl_replay_bad";
  ReplayLogs logs;
  std::unique_ptr<EmbeddedRun> run = Make(c);
  LoopHooks hooks;
  hooks.on_episode = [&](const EpisodeRow& row) -> absl::Status {
    if (row.episode == 1) {
      if (absl::Status s = logs.Save(*run, row.episode); !s.ok()) return s;
      return absl::CancelledError("stopped");
    }
    return absl::OkStatus();
  };
  ASSERT_EQ(run->Run(hooks).code(), absl::StatusCode::kCancelled);
  const std::string path = dir + "/" + ReplayLogFile(logs.at->generation);
  const std::string good = logs.files[logs.at->generation];
  logs.Write(dir);
  ASSERT_TRUE(ParseResumeState(logs.state, dir).ok());
  auto refused = [&](const std::string& bytes) {
    std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
    absl::StatusOr<ResumeState> s = ParseResumeState(logs.state, dir);
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(s.status().message(), HasSubstr(path));
    return std::string(s.status().message());
  };
  EXPECT_THAT(refused(good.substr(0, good.size() - 1)), HasSubstr("fewer than"));
  std::string header = good;
  header[20] ^= 1;  // inside the tag
  EXPECT_THAT(refused(header), HasSubstr("not a"));
  // The last record's last entry (done) made 0.5.
  std::string record = good;
  const double half = 0.5;
  std::memcpy(record.data() + record.size() - 8, &half, 8);
  EXPECT_THAT(refused(record), HasSubstr("record"));
  std::filesystem::remove(path);
  absl::StatusOr<ResumeState> missing = ParseResumeState(logs.state, dir);
  EXPECT_THAT(missing.status().message(), HasSubstr(path));
  EXPECT_THAT(missing.status().message(), HasSubstr("cannot resume"));
}

}  // namespace
}  // namespace scfl::experiment
