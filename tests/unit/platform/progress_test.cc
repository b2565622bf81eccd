// The progress line of `scfl run` fits the terminal and shows an ETA; the run ends with a
// per-phase summary (services/platform/progress.h).
#include "services/platform/progress.h"

#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

::scfl::v1::EpisodeSummary Episode(const std::string& phase, int episode, int in_phase,
                                   double reward) {
  ::scfl::v1::EpisodeSummary e;
  e.set_method("scfl");
  e.set_phase(phase);
  e.set_episode(episode);
  e.set_episode_in_phase(in_phase);
  e.mutable_kpis()->set_throughput_mbps(250.5);
  e.mutable_kpis()->set_jfi_rate(0.75);
  e.mutable_kpis()->set_jfi_load(0.5);
  e.mutable_kpis()->set_coverage(0.875);
  e.mutable_kpis()->set_min_qos_mbps(1.25);
  e.set_total_reward(reward);
  e.set_rounds(40);
  return e;
}

TEST(Progress, TheLineFitsTheWidthKeepingPhaseEpisodeAndEta) {
  std::ostringstream err;
  Progress p(err, 75, Progress::Options{});
  const auto e = Episode("suburban", 30, 4, 812.25);
  const std::string full = p.Line(e, 5234, 83, 0);
  for (const char* s : {"[scfl] suburban 5 | ", "ep 31/75", "thr 250.5 Mbit/s", "JFI 0.750",
                        "J_load 0.500", "cov 0.875", "minQoS 1.25 Mbit/s", "reward 812.2",
                        "40 rounds", "5234 steps/s", "ETA 1m23s"}) {
    EXPECT_THAT(full, HasSubstr(s));
  }
  for (int width : {40, 60, 80, 100, 200}) {
    const std::string line = p.Line(e, 5234, 83, width);
    EXPECT_LT(line.size(), static_cast<size_t>(width)) << line;
    EXPECT_THAT(line, HasSubstr("suburban 5")) << width;
    EXPECT_THAT(line, HasSubstr("ep 31/75")) << width;
    EXPECT_THAT(line, HasSubstr("ETA 1m23s")) << width;
  }
  // Least useful first: at 60 columns steps/s and rounds are gone, the reward stays.
  const std::string narrow = p.Line(e, 5234, 83, 60);
  EXPECT_THAT(narrow, Not(HasSubstr("steps/s")));
  EXPECT_THAT(narrow, Not(HasSubstr("rounds")));
  EXPECT_THAT(narrow, HasSubstr("reward 812.2"));
  // Far too narrow: cut, never wider.
  EXPECT_LE(p.Line(e, 5234, 83, 10).size(), 9u);
}

TEST(Progress, WholeLinesOffATerminalAndInPlaceOnOne) {
  std::ostringstream file, tty;
  Progress off(file, 2, Progress::Options{.tty = 0});
  Progress on(tty, 2, Progress::Options{.tty = 1, .width = 50});
  for (Progress* p : {&off, &on}) {
    p->Episode(Episode("urban", 0, 0, 1.0), 100);
    p->Episode(Episode("urban", 1, 1, 2.0), 100);
    p->Finish();
  }
  const std::string f = file.str(), t = tty.str();
  EXPECT_EQ(std::count(f.begin(), f.end(), '\n'), 2);
  EXPECT_THAT(f, Not(HasSubstr("\r")));
  EXPECT_THAT(t, HasSubstr("\r\033[K"));
  EXPECT_EQ(std::count(t.begin(), t.end(), '\n'), 1);  // Finish's
  std::string last = t.substr(t.rfind("\033[K") + 3);
  last.pop_back();
  EXPECT_LT(last.size(), 50u) << last;
}

TEST(Progress, TheSummaryHasOneRowPerPhaseInChainOrder) {
  std::ostringstream err, out;
  Progress p(err, false, 14);
  int k = 0;
  for (int i = 0; i < 8; ++i, ++k) p.Episode(Episode("urban", k, i, 10.0 * i), 100);
  for (int i = 0; i < 6; ++i, ++k) p.Episode(Episode("rural", k, i, 100.0 + i), 100);
  EXPECT_EQ(err.str(), "");  // disabled: no line
  p.PrintSummary(out);
  const std::string s = out.str();
  const size_t urban = s.find("\n  urban "), rural = s.find("\n  rural ");
  for (size_t from = 0, to; (to = s.find('\n', from)) != std::string::npos; from = to + 1) {
    EXPECT_LE(to - from, 78u) << "fits 80 columns: " << s.substr(from, to - from);
  }
  ASSERT_NE(urban, std::string::npos) << s;
  ASSERT_NE(rural, std::string::npos) << s;
  EXPECT_LT(urban, rural);
  // urban: first 5 rewards 0..40 (mean 20), last 5 30..70 (mean 50); rural 102 -> 103.
  EXPECT_THAT(s.substr(urban, rural - urban), HasSubstr(" 20.0 -> 50.0 "));
  EXPECT_THAT(s.substr(rural), HasSubstr(" 102.0 -> 103.0 "));
  EXPECT_THAT(s.substr(urban, rural - urban), HasSubstr("  urban        8 "));
  std::ostringstream none;
  Progress(err, false, 1).PrintSummary(none);
  EXPECT_EQ(none.str(), "");
}

TEST(Progress, DurationsReadAsAPersonWould) {
  EXPECT_EQ(FormatDuration(3.25), "3.2s");
  EXPECT_EQ(FormatDuration(42), "42s");
  EXPECT_EQ(FormatDuration(83), "1m23s");
  EXPECT_EQ(FormatDuration(3725), "1h02m");
  EXPECT_EQ(FormatDuration(-1), "?");
}

}  // namespace
}  // namespace scfl::services
