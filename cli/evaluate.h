// `scfl evaluate`: the SPEC 7 contract over core/env/deployment.h.
#ifndef SCFL_CLI_EVALUATE_H_
#define SCFL_CLI_EVALUATE_H_

#include <iosfwd>
#include <string>

#include "absl/status/statusor.h"
#include "core/env/deployment.h"

namespace scfl::cli {

// Parses the scenario JSON of SPEC 7 strictly: unknown keys, wrong types and wrong arities are
// errors naming the key. Returns InvalidArgument with a one-line message.
absl::StatusOr<env::Deployment> ParseScenario(const std::string& json_text);

// The SPEC 7 output document for a result (keys in the documented order).
std::string ResultToJson(const env::DeploymentResult& result);

// Reads a scenario from `in`, writes the result JSON to `out` and returns 0; on bad input writes one
// line "scfl evaluate: <problem>" to `err`, nothing to `out`, and returns 2.
int RunEvaluate(std::istream& in, std::ostream& out, std::ostream& err);

}  // namespace scfl::cli

#endif  // SCFL_CLI_EVALUATE_H_
