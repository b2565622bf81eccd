// `scfl eval-scenario` (old name `scfl evaluate`, an alias): the SPEC 7 contract (core/experiment/scenario.h, shared with the EnvService).
#ifndef SCFL_CLI_EVALUATE_H_
#define SCFL_CLI_EVALUATE_H_

#include <iosfwd>
#include <string>

#include "absl/status/statusor.h"
#include "core/env/deployment.h"
#include "core/experiment/scenario.h"

namespace scfl::cli {

// The parser and the output document live in core/experiment/scenario.h.
using experiment::ParseScenario;
using experiment::ResultToJson;

// Reads a scenario from `in`, writes the result JSON to `out` and returns 0; on bad input writes one
// line "scfl eval-scenario: <problem>" to `err`, nothing to `out`, and returns 2.
int RunEvaluate(std::istream& in, std::ostream& out, std::ostream& err);

}  // namespace scfl::cli

#endif  // SCFL_CLI_EVALUATE_H_
