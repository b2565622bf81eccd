// Usage errors of the command-line tools, the same way in every subcommand: an unknown subcommand
// or option is named with the nearest valid name, and every usage error is one line on stderr and
// exit status 2 (--help and --version exit 0).
#ifndef SCFL_CLI_USAGE_H_
#define SCFL_CLI_USAGE_H_

#include <iosfwd>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>

namespace scfl::cli {

// The candidate `word` abbreviates, if it abbreviates exactly one ("distrib" -> "distributed");
// else the candidate closest to `word` by edit distance (insertions, deletions, substitutions and
// adjacent swaps), if it is close enough to be a typo (distance <= max(2, |word| / 3)); else "".
std::string Nearest(std::string_view word, const std::vector<std::string>& candidates);

// Checks argv against the subcommands and options `app` defines, before CLI11 parses it (CLI11
// reports a missing required option before an unknown one, and an unknown subcommand as "a
// subcommand is required"). Returns -1 when CLI11 may parse argv, else 2 after one line on `err`,
// e.g. `scfl: unknown subcommand "rn" (did you mean "run"?)` or
// `scfl run: unknown option --confg (did you mean --config?)`.
int CheckUsage(const CLI::App& app, int argc, const char* const* argv, std::ostream& err);

// What to do with a CLI11 parse error: --help / --version print to `out` and return 0; anything
// else is one line "PROGRAM: <problem>" on `err` and 2.
int ExitOnParseError(const CLI::App& app, const CLI::ParseError& e, std::ostream& out,
                     std::ostream& err);

// `value` of option `option` must be one of `choices`: "" if it is, else the one-line problem
// naming the choices and the nearest one, e.g.
// `--mode distrib: expected one of embedded, distributed, remote (did you mean distributed?)`.
std::string CheckChoice(std::string_view option, std::string_view value,
                        const std::vector<std::string>& choices);

// A CLI11 check for an unsigned 64-bit option (a seed): digits only, at most 2^64 - 1. CLI11
// itself turns "-1" into 18446744073709551615; with this check `--seed -1` is refused as
// `--seed: expected an unsigned integer (0 to 18446744073709551615), got -1`.
CLI::Validator UnsignedInteger();

}  // namespace scfl::cli

#endif  // SCFL_CLI_USAGE_H_
