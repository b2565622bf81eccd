#include "cli/config_check.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace scfl::cli {
namespace {

std::string KeyOf(const std::string& assignment) {
  return assignment.substr(0, assignment.find('='));
}

// An override of `override_key` is the source of an error about `error_key` when one is the other
// or contains it ("chain" -> "chain.0.preset"; "nonexist.key" -> "nonexist").
bool Covers(const std::string& override_key, const std::string& error_key) {
  auto within = [](const std::string& inner, const std::string& outer) {
    return inner.size() > outer.size() && inner.compare(0, outer.size(), outer) == 0 &&
           inner[outer.size()] == '.';
  };
  return override_key == error_key || within(override_key, error_key) ||
         within(error_key, override_key);
}

// The source of a problem with `error_key`: the overrides of that key ("LABEL: message"), else
// the file ("PATH: message").
std::string Blame(const std::string& path, const std::vector<Override>& overrides,
                  const std::string& error_key, const std::string& message) {
  std::vector<std::string> sources;
  for (const Override& o : overrides) {
    if (Covers(KeyOf(o.assignment), error_key)) sources.push_back(o.label);
  }
  return absl::StrCat(sources.empty() ? path : absl::StrJoin(sources, ", "), ": ", message);
}

// What a run may not have although the config format allows it (core/experiment/config.h keeps a
// phase of 0 episodes loadable): a phase of 0 episodes would be left out of the run silently.
absl::Status CheckRunnable(const experiment::RunConfig& c, const std::string& path,
                           const std::vector<Override>& overrides) {
  const auto& phases = c.run.chain.phases;
  for (size_t p = 0; p < phases.size(); ++p) {
    if (phases[p].episodes <= 0) {
      const std::string key = absl::StrCat("chain.", p, ".episodes");
      return absl::InvalidArgumentError(Blame(
          path, overrides, key,
          absl::StrCat(key, ": must be > 0 (got ", phases[p].episodes, "; a phase of 0 episodes "
                       "would be left out of the run)")));
    }
  }
  return absl::OkStatus();
}

}  // namespace

std::vector<Override> SetOverrides(const std::vector<std::string>& sets) {
  std::vector<Override> o;
  for (const std::string& s : sets) o.push_back({"--set " + s, s});
  return o;
}

absl::StatusOr<experiment::RunConfig> LoadConfigNamingTheSource(
    const std::string& path, const std::vector<Override>& overrides) {
  // Unreadable, a folder, empty: the message names the path once.
  absl::StatusOr<std::string> text = experiment::ReadConfigFile(path);
  if (!text.ok()) return text.status();
  std::vector<std::string> assignments;
  for (const Override& o : overrides) assignments.push_back(o.assignment);
  absl::StatusOr<experiment::RunConfig> config = experiment::ParseRunConfig(*text, assignments);
  if (config.ok()) {
    if (absl::Status s = CheckRunnable(*config, path, overrides); !s.ok()) return s;
    return config;
  }
  const absl::Status& s = config.status();
  const std::string message(s.message());
  // The file alone is refused with the same message: the file's own value is wrong.
  if (overrides.empty()) return absl::Status(s.code(), absl::StrCat(path, ": ", message));
  if (absl::StatusOr<experiment::RunConfig> alone = experiment::ParseRunConfig(*text);
      !alone.ok() && alone.status().message() == s.message()) {
    return absl::Status(s.code(), absl::StrCat(path, ": ", message));
  }
  // A malformed override already names itself ("--set \"x\": expected KEY=VALUE ...").
  if (message.rfind("--set", 0) == 0) return s;
  // Else the override(s) of the key the message names ("KEY: problem"), or all of them.
  const std::string error_key = message.substr(0, message.find(": "));
  std::vector<std::string> sources;
  for (const Override& o : overrides) {
    if (Covers(KeyOf(o.assignment), error_key)) sources.push_back(o.label);
  }
  if (sources.empty()) {
    for (const Override& o : overrides) sources.push_back(o.label);
    return absl::Status(s.code(), absl::StrCat(message, " (with ", absl::StrJoin(sources, ", "),
                                               " on ", path, ")"));
  }
  return absl::Status(s.code(), absl::StrCat(absl::StrJoin(sources, ", "), ": ", message));
}

}  // namespace scfl::cli
