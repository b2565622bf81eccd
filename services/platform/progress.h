// `scfl run`'s progress line and its end-of-run per-phase summary.
//
// The line (on `err`, one per episode) shows the phase and its episode, the chain episode, the five
// KPIs, the reward, the rounds, steps/s and an ETA (elapsed time per finished episode times the
// episodes left). On a terminal it is rewritten in place and fits the terminal's width: fields are
// dropped from the least useful (steps/s, rounds, min QoS, ...) until it fits; phase, episode and
// ETA stay. Elsewhere (a file, a pipe) every line is written whole.
#ifndef SCFL_SERVICES_PLATFORM_PROGRESS_H_
#define SCFL_SERVICES_PLATFORM_PROGRESS_H_

#include <chrono>
#include <iosfwd>
#include <string>
#include <vector>

#include "scfl/v1/common.pb.h"

namespace scfl::services {

class Progress {
 public:
  struct Options {
    bool enabled = true;  // false: no line (the summary is still kept)
    int tty = -1;         // 1: rewrite in place and fit `width`; 0: whole lines; -1: isatty(stderr)
    int width = 0;        // columns on a terminal; 0: the terminal's (TIOCGWINSZ, $COLUMNS, 80)
  };
  Progress(std::ostream& err, bool enabled, int total_episodes);
  Progress(std::ostream& err, int total_episodes, const Options& options);

  // One finished episode; `steps_per_second` over that episode.
  void Episode(const ::scfl::v1::EpisodeSummary& e, double steps_per_second);
  // Ends the in-place line (a newline on a terminal).
  void Finish();
  // A line of its own on `err` (with or without the progress line): on a terminal it replaces the
  // in-place line, which the next episode draws again.
  void Note(const std::string& line);
  // The per-phase table, in chain order: episodes, wall time, the reward of the phase's first and
  // last episodes (means of up to 5) and the last episodes' KPIs. Nothing when no episode ended.
  void PrintSummary(std::ostream& out) const;

  // The line for `e` fitted to `width` columns (0: no limit), for tests and Episode().
  std::string Line(const ::scfl::v1::EpisodeSummary& e, double steps_per_second,
                   double eta_seconds, int width) const;

 private:
  struct Phase {
    std::string name;
    std::vector<::scfl::v1::EpisodeSummary> episodes;
    double seconds = 0;  // wall time from the previous phase's end (or the start) to its last episode
  };

  std::ostream& err_;
  Options options_;
  bool tty_;
  int total_;
  int done_ = 0;
  std::chrono::steady_clock::time_point start_, phase_start_, last_episode_;
  std::vector<Phase> phases_;
};

// "1h02m", "3m05s", "12s": a duration for the ETA and the summary.
std::string FormatDuration(double seconds);

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_PROGRESS_H_
