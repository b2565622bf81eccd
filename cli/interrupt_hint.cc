#include "cli/interrupt_hint.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <string_view>

namespace scfl::cli {
namespace {

// Built before the handler is installed; the handler only reads them (async-signal-safe calls only).
std::string* g_resume_line = nullptr;
std::string* g_nothing_line = nullptr;
std::string* g_marker = nullptr;

void OnInterrupt(int sig) {
  const std::string& line = access(g_marker->c_str(), F_OK) == 0 ? *g_resume_line : *g_nothing_line;
  (void)!write(STDERR_FILENO, line.data(), line.size());
  signal(sig, SIG_DFL);
  raise(sig);
}

std::string Quote(std::string_view word) {
  const bool plain = !word.empty() && std::all_of(word.begin(), word.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
           std::string_view("-_./=:,+@%").find(c) != std::string_view::npos;
  });
  if (plain) return std::string(word);
  std::string q = "'";
  for (char c : word) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace

std::string ResumeCommand(int argc, const char* const* argv, const std::string& dir) {
  static const std::vector<std::string_view> kWithValue = {"--config", "--out",  "--seed",
                                                           "--method", "--set", "--resume"};
  std::string cmd = argc > 0 ? Quote(argv[0]) : "scfl";
  int i = 1;
  while (i < argc && std::string_view(argv[i]) != "run") ++i;
  cmd += " run";
  for (++i; i < argc; ++i) {
    const std::string_view a = argv[i];
    const std::string_view name = a.substr(0, a.find('='));
    if (a == "--overwrite") continue;
    if (std::find(kWithValue.begin(), kWithValue.end(), name) != kWithValue.end()) {
      if (name == a) ++i;  // "--config FILE": skip the value too
      continue;
    }
    cmd += " " + Quote(a);
  }
  return cmd + " --resume " + Quote(dir);
}

void InstallInterruptHint(const std::string& command, const std::string& dir) {
  const std::string lead = isatty(STDERR_FILENO) ? "\n" : "";  // after a progress line
  g_resume_line = new std::string(lead + "scfl run: interrupted; resume with: " + command + "\n");
  g_nothing_line = new std::string(lead + "scfl run: interrupted before the run folder " + dir +
                                   " was written; nothing to resume\n");
  g_marker = new std::string(dir + "/config.yaml");
  struct sigaction sa {};
  sa.sa_handler = OnInterrupt;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

}  // namespace scfl::cli
