// The SPEC 7 scenario contract as text: the JSON a user gives `scfl evaluate` (and the
// EnvService's EvaluateDeployment) and the JSON they get back, over core/env/deployment.h. The
// one implementation both callers share.
#ifndef SCFL_CORE_EXPERIMENT_SCENARIO_H_
#define SCFL_CORE_EXPERIMENT_SCENARIO_H_

#include <string>

#include "absl/status/statusor.h"
#include "core/env/deployment.h"

namespace scfl::experiment {

// Parses the scenario JSON of SPEC 7 strictly: unknown keys, wrong types and wrong arities are
// errors naming the key. Returns InvalidArgument with a one-line message.
absl::StatusOr<env::Deployment> ParseScenario(const std::string& json_text);

// The SPEC 7 output document for a result (keys in the documented order), on one line.
std::string ResultToJson(const env::DeploymentResult& result);

// ParseScenario, env::EvaluateDeployment with the SPEC constants (env::SwarmConfig{}), then
// ResultToJson. Errors: InvalidArgument with a one-line message naming the problem.
absl::StatusOr<std::string> EvaluateScenarioJson(const std::string& json_text);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_SCENARIO_H_
