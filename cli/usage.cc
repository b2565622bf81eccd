#include "cli/usage.h"

#include <algorithm>
#include <ostream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_join.h"

namespace scfl::cli {
namespace {

// Optimal string alignment distance (Damerau-Levenshtein without repeated edits of a substring).
int Distance(std::string_view a, std::string_view b) {
  const size_t n = a.size(), m = b.size();
  std::vector<std::vector<int>> d(n + 1, std::vector<int>(m + 1));
  for (size_t i = 0; i <= n; ++i) d[i][0] = static_cast<int>(i);
  for (size_t j = 0; j <= m; ++j) d[0][j] = static_cast<int>(j);
  for (size_t i = 1; i <= n; ++i) {
    for (size_t j = 1; j <= m; ++j) {
      const int cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) {
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      }
    }
  }
  return d[n][m];
}

std::string Program(const CLI::App& app) {
  std::string name = app.get_name();
  for (const CLI::App* p = app.get_parent(); p != nullptr; p = p->get_parent()) {
    name = p->get_name() + " " + name;
  }
  return name;
}

// "--config", "-h", ... of every option of `app`.
std::vector<std::string> OptionNames(const CLI::App& app) {
  std::vector<std::string> names;
  for (const CLI::Option* o : app.get_options()) {
    for (const std::string& l : o->get_lnames()) names.push_back("--" + l);
    for (const std::string& s : o->get_snames()) names.push_back("-" + s);
  }
  return names;
}

std::string DidYouMean(const std::string& nearest) {
  return nearest.empty() ? "" : " (did you mean " + nearest + "?)";
}

// Every option token of argv[from, argc) must be an option of `app`.
int CheckOptions(const CLI::App& app, int from, int argc, const char* const* argv,
                 std::ostream& err) {
  const std::vector<std::string> names = OptionNames(app);
  for (int i = from; i < argc; ++i) {
    const std::string_view token = argv[i];
    if (token == "--") break;  // everything after is positional
    if (token.size() < 2 || token[0] != '-') continue;
    // A negative number is a value ("-1"), not an option.
    if (token[1] == '.' || (token[1] >= '0' && token[1] <= '9')) continue;
    std::string name(token.substr(0, token.find('=')));
    if (token[1] != '-' && name.size() > 2) name = name.substr(0, 2);  // -xVALUE
    if (std::find(names.begin(), names.end(), name) != names.end()) continue;
    err << Program(app) << ": unknown option " << name << DidYouMean(Nearest(name, names))
        << "; see " << Program(app) << " --help\n";
    return 2;
  }
  return -1;
}

}  // namespace

std::string Nearest(std::string_view word, const std::vector<std::string>& candidates) {
  // An abbreviation of exactly one candidate ("distrib") is that candidate.
  std::string prefix_of;
  int prefixes = 0;
  for (const std::string& c : candidates) {
    if (word.size() >= 2 && c.size() > word.size() && c.compare(0, word.size(), word) == 0) {
      prefix_of = c;
      ++prefixes;
    }
  }
  if (prefixes == 1) return prefix_of;
  std::string best;
  int best_d = static_cast<int>(std::max<size_t>(2, word.size() / 3)) + 1;
  for (const std::string& c : candidates) {
    const int d = Distance(word, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

int CheckUsage(const CLI::App& app, int argc, const char* const* argv, std::ostream& err) {
  const std::vector<const CLI::App*> subs =
      app.get_subcommands([](const CLI::App*) { return true; });
  std::vector<std::string> sub_names;  // names, then aliases (an old name still works)
  for (const CLI::App* s : subs) sub_names.push_back(s->get_name());
  const std::string listed = absl::StrJoin(sub_names, ", ");  // without the aliases
  for (const CLI::App* s : subs) {
    for (const std::string& a : s->get_aliases()) sub_names.push_back(a);
  }
  int i = 1;
  // Options of the program itself (--help, --version) come before the subcommand.
  for (; i < argc && argv[i][0] == '-'; ++i) {
    if (const int code = CheckOptions(app, i, i + 1, argv, err); code >= 0) return code;
    return -1;  // --help or --version: CLI11 answers it
  }
  if (subs.empty()) return CheckOptions(app, 1, argc, argv, err);
  if (i == argc) {
    err << Program(app) << ": a subcommand is required: " << listed
        << "; see " << Program(app) << " --help\n";
    return 2;
  }
  const std::string word = argv[i];
  for (const CLI::App* s : subs) {
    const std::vector<std::string>& aliases = s->get_aliases();
    if (s->get_name() == word || std::find(aliases.begin(), aliases.end(), word) != aliases.end()) {
      return CheckOptions(*s, i + 1, argc, argv, err);
    }
  }
  const std::string nearest = Nearest(word, sub_names);
  err << Program(app) << ": unknown subcommand \"" << word << "\""
      << (nearest.empty() ? "" : " (did you mean \"" + nearest + "\"?)")
      << "; subcommands: " << listed << "\n";
  return 2;
}

int ExitOnParseError(const CLI::App& app, const CLI::ParseError& e, std::ostream& out,
                     std::ostream& err) {
  if (e.get_exit_code() == 0) return app.exit(e, out, err);  // --help, --version
  std::string program = Program(app);
  for (const CLI::App* s : app.get_subcommands()) program = Program(*s);  // the one parsed
  err << program << ": " << e.what() << "; see " << program << " --help\n";
  return 2;
}

std::string CheckChoice(std::string_view option, std::string_view value,
                        const std::vector<std::string>& choices) {
  if (std::find(choices.begin(), choices.end(), value) != choices.end()) return "";
  const std::string nearest = Nearest(value, choices);
  return std::string(option) + " " + std::string(value) + ": expected one of " +
         absl::StrJoin(choices, ", ") + DidYouMean(nearest);
}

CLI::Validator UnsignedInteger() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        uint64_t value = 0;
        const bool digits = !text.empty() && std::all_of(text.begin(), text.end(), [](char c) {
          return c >= '0' && c <= '9';
        });
        if (digits && absl::SimpleAtoi(text, &value)) return "";
        return "expected an unsigned integer (0 to 18446744073709551615), got " + text;
      },
      "UINT");
}

}  // namespace scfl::cli
