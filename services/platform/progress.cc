#include "services/platform/progress.h"

#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <ostream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"

namespace scfl::services {
namespace {

using Clock = std::chrono::steady_clock;

int TerminalWidth() {
  winsize w = {};
  if (ioctl(STDERR_FILENO, TIOCGWINSZ, &w) == 0 && w.ws_col > 0) return w.ws_col;
  int columns = 0;
  if (const char* c = std::getenv("COLUMNS"); c != nullptr && absl::SimpleAtoi(c, &columns) &&
                                              columns > 0) {
    return columns;
  }
  return 80;
}

// The mean of f over episodes [from, to).
template <typename F>
double Mean(const std::vector<::scfl::v1::EpisodeSummary>& e, size_t from, size_t to, F f) {
  double sum = 0;
  for (size_t i = from; i < to; ++i) sum += f(e[i]);
  return to > from ? sum / static_cast<double>(to - from) : 0.0;
}

constexpr size_t kSummaryEpisodes = 5;

}  // namespace

std::string FormatDuration(double seconds) {
  if (!(seconds >= 0) || !std::isfinite(seconds)) return "?";
  const long s = std::lround(seconds);
  if (s >= 3600) return absl::StrFormat("%dh%02dm", s / 3600, (s % 3600) / 60);
  if (s >= 60) return absl::StrFormat("%dm%02ds", s / 60, s % 60);
  if (seconds < 10) return absl::StrFormat("%.1fs", seconds);
  return absl::StrFormat("%ds", s);
}

Progress::Progress(std::ostream& err, bool enabled, int total_episodes)
    : Progress(err, total_episodes, Options{.enabled = enabled}) {}

Progress::Progress(std::ostream& err, int total_episodes, const Options& options)
    : err_(err),
      options_(options),
      tty_(options.tty < 0 ? isatty(STDERR_FILENO) == 1 : options.tty == 1),
      total_(total_episodes),
      start_(Clock::now()),
      phase_start_(start_),
      last_episode_(start_) {}

std::string Progress::Line(const ::scfl::v1::EpisodeSummary& e, double steps_per_second,
                           double eta_seconds, int width) const {
  // In display order; `keep` ranks what stays when the line is too wide (higher stays longer).
  struct Field {
    std::string text;
    int keep;
    const char* before;  // separator before the field
  };
  const std::vector<Field> fields = {
      {"[scfl]", 85, ""},
      {absl::StrFormat("%s %d", e.phase(), e.episode_in_phase() + 1), 100, " "},
      {absl::StrFormat("ep %d/%d", e.episode() + 1, total_), 100, " | "},
      {absl::StrFormat("thr %.1f Mbit/s", e.kpis().throughput_mbps()), 70, " | "},
      {absl::StrFormat("JFI %.3f", e.kpis().jfi_rate()), 60, "  "},
      {absl::StrFormat("J_load %.3f", e.kpis().jfi_load()), 50, "  "},
      {absl::StrFormat("cov %.3f", e.kpis().coverage()), 55, "  "},
      {absl::StrFormat("minQoS %.2f Mbit/s", e.kpis().min_qos_mbps()), 40, "  "},
      {absl::StrFormat("reward %.1f", e.total_reward()), 80, " | "},
      {absl::StrFormat("%d rounds", e.rounds()), 30, " | "},
      {absl::StrFormat("%.0f steps/s", steps_per_second), 20, " | "},
      {"ETA " + FormatDuration(eta_seconds), 100, " | "},
  };
  std::vector<bool> shown(fields.size(), true);
  auto render = [&] {
    std::string line;
    for (size_t i = 0; i < fields.size(); ++i) {
      if (!shown[i]) continue;
      if (!line.empty()) line += fields[i].before;
      line += fields[i].text;
    }
    return line;
  };
  std::string line = render();
  if (width <= 0) return line;
  // Leave the last column free: writing into it makes some terminals wrap.
  const size_t fit = static_cast<size_t>(std::max(width - 1, 1));
  while (line.size() > fit) {
    size_t drop = fields.size();
    for (size_t i = 0; i < fields.size(); ++i) {
      if (shown[i] && fields[i].keep < 100 &&
          (drop == fields.size() || fields[i].keep < fields[drop].keep)) {
        drop = i;
      }
    }
    if (drop == fields.size()) break;
    shown[drop] = false;
    line = render();
  }
  if (line.size() > fit) line.resize(fit);
  return line;
}

void Progress::Episode(const ::scfl::v1::EpisodeSummary& e, double steps_per_second) {
  const Clock::time_point now = Clock::now();
  ++done_;
  if (phases_.empty() || phases_.back().name != e.phase()) {
    phases_.push_back({e.phase(), {}, 0});
    phase_start_ = last_episode_;  // a phase's time runs from the previous phase's last episode
  }
  Phase& phase = phases_.back();
  phase.episodes.push_back(e);
  phase.seconds = std::chrono::duration<double>(now - phase_start_).count();
  last_episode_ = now;
  if (!options_.enabled) return;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double eta = done_ > 0 ? elapsed / done_ * std::max(0, total_ - done_) : 0.0;
  const int width = tty_ ? (options_.width > 0 ? options_.width : TerminalWidth()) : 0;
  err_ << (tty_ ? "\r\033[K" : "") << Line(e, steps_per_second, eta, width) << (tty_ ? "" : "\n")
       << std::flush;
}

void Progress::Finish() {
  if (options_.enabled && tty_ && done_ > 0) err_ << "\n" << std::flush;
}

void Progress::Note(const std::string& line) {
  err_ << (options_.enabled && tty_ ? "\r\033[K" : "") << line << "\n" << std::flush;
}

void Progress::PrintSummary(std::ostream& out) const {
  if (phases_.empty()) return;
  // 78 columns: fits a terminal of 80.
  out << absl::StrFormat("per phase: reward of the first -> last %d episodes, KPIs of the last %d\n",
                         kSummaryEpisodes, kSummaryEpisodes);
  out << absl::StrFormat("  %-9s %4s %7s %20s %6s %5s %6s %5s %6s\n", "phase", "eps", "time",
                         "reward", "Mbit/s", "JFI", "J_load", "cov", "minQoS");
  for (const Phase& p : phases_) {
    const auto& e = p.episodes;
    const size_t n = e.size(), k = std::min(n, kSummaryEpisodes);
    using E = ::scfl::v1::EpisodeSummary;
    const double first = Mean(e, 0, k, [](const E& x) { return x.total_reward(); });
    const double last = Mean(e, n - k, n, [](const E& x) { return x.total_reward(); });
    out << absl::StrFormat(
        "  %-9s %4d %7s %8.1f -> %-8.1f %6.1f %5.3f %6.3f %5.3f %6.3f\n", p.name,
        static_cast<int>(n), FormatDuration(p.seconds), first, last,
        Mean(e, n - k, n, [](const E& x) { return x.kpis().throughput_mbps(); }),
        Mean(e, n - k, n, [](const E& x) { return x.kpis().jfi_rate(); }),
        Mean(e, n - k, n, [](const E& x) { return x.kpis().jfi_load(); }),
        Mean(e, n - k, n, [](const E& x) { return x.kpis().coverage(); }),
        Mean(e, n - k, n, [](const E& x) { return x.kpis().min_qos_mbps(); }));
  }
}

}  // namespace scfl::services
