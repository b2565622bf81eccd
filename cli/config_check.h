// A run config loaded the way `scfl run` and `scfl sweep` load it, with an error that names where
// the problem is: the config file, or the command-line override that brought it in.
//
// core/experiment/config.h's LoadRunConfig ends every error with "(in FILE)", also when the file is
// fine and a --set override is what is wrong; callers that prefix the path again print it twice.
// LoadConfigNamingTheSource says it once, and blames the override when the file alone is valid:
//   --set run.seed=-1: run.seed: expected an unsigned integer, got -1
//   configs/bad.yaml: training.epochs: must be > 0 (got 0)      (the file's own value)
//   nonexistent.yaml: cannot read the config file
// It also refuses what the format allows but a run may not have: a phase of 0 episodes.
#ifndef SCFL_CLI_CONFIG_CHECK_H_
#define SCFL_CLI_CONFIG_CHECK_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/experiment/config.h"

namespace scfl::cli {

// One override as the user wrote it (`label`, e.g. "--set chain.0.episodes=0", "--method foo",
// "--grid chain.*.episodes=0") and as the config takes it (`assignment`, "KEY=VALUE").
struct Override {
  std::string label;
  std::string assignment;
};

// The overrides of a list of --set values, each labelled "--set KEY=VALUE".
std::vector<Override> SetOverrides(const std::vector<std::string>& sets);

// LoadRunConfig(path, assignments), with the error as above (same status code).
absl::StatusOr<experiment::RunConfig> LoadConfigNamingTheSource(
    const std::string& path, const std::vector<Override>& overrides);

}  // namespace scfl::cli

#endif  // SCFL_CLI_CONFIG_CHECK_H_
