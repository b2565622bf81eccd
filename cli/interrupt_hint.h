// What `scfl run` prints when it is stopped by Ctrl-C (SIGINT) or SIGTERM: one line on stderr with
// the exact command that resumes the run, then the process dies of the signal as before (exit
// status 130 for SIGINT in a shell). A run killed at any instant resumes to the same bytes
// (docs/reliability.md), so the signal is not caught to stop "cleanly": only the hint is added.
#ifndef SCFL_CLI_INTERRUPT_HINT_H_
#define SCFL_CLI_INTERRUPT_HINT_H_

#include <string>
#include <vector>

namespace scfl::cli {

// The command that resumes the run of the `scfl run` command line argv[0..argc) in `dir`: the same
// program and options (mode, addresses, credentials, metrics, --no-progress ...) without those
// that define a new run (--config, --out, --overwrite, --seed, --method, --set, --resume), plus
// --resume DIR; each word quoted for a POSIX shell when it needs it.
std::string ResumeCommand(int argc, const char* const* argv, const std::string& dir);

// Installs the SIGINT and SIGTERM handlers: "scfl run: interrupted; resume with: COMMAND" when
// `dir`/config.yaml exists at that moment, else "scfl run: interrupted before the run folder DIR
// was written; nothing to resume". The handler writes the line and re-raises the signal.
void InstallInterruptHint(const std::string& command, const std::string& dir);

}  // namespace scfl::cli

#endif  // SCFL_CLI_INTERRUPT_HINT_H_
