// The SPEC 7 scenario contract as text: the JSON a user gives `scfl evaluate` (and the
// EnvService's EvaluateDeployment) and the JSON they get back, over core/env/deployment.h. The
// one implementation both callers share.
#ifndef SCFL_CORE_EXPERIMENT_SCENARIO_H_
#define SCFL_CORE_EXPERIMENT_SCENARIO_H_

#include <cstddef>
#include <string>

#include "absl/status/statusor.h"
#include "core/env/deployment.h"

namespace scfl::experiment {

// Parses the scenario JSON of SPEC 7 strictly: unknown keys, wrong types and wrong arities are
// errors naming the key. Returns InvalidArgument with a one-line message.
//
// Bounds (docs/reliability.md, "Bounds"): at most kMaxScenarioUavs UAVs (env.num_uavs's range) and
// kMaxScenarioUsers users (100x the SPEC's largest M = 140, yet one evaluation stays below ~100 MB);
// |uav_speeds_mps| <= kMaxScenarioSpeedMps and |shadowing_db| <= kMaxScenarioShadowingDb (finite
// but huge values would overflow P_fly and the SINR); a number JSON cannot hold as a double
// (1e999) is malformed JSON. A text longer than kMaxScenarioBytes is refused before it is parsed
// (a parsed JSON document takes ~12x its text: a 58 MB scenario took 690 MB to be refused by its
// user count); the bound leaves 64 characters for every number of the largest legal scenario
// (20,000 users with their shadowing, 64 UAVs with their speeds: ~61,000 numbers).
inline constexpr int kMaxScenarioUavs = 64;
inline constexpr int kMaxScenarioUsers = 20000;
inline constexpr double kMaxScenarioSpeedMps = 1000;
inline constexpr double kMaxScenarioShadowingDb = 1000;
inline constexpr size_t kMaxScenarioBytes = 4 << 20;  // 4 MiB
absl::StatusOr<env::Deployment> ParseScenario(const std::string& json_text);

// The SPEC 7 output document for a result (keys in the documented order), on one line.
std::string ResultToJson(const env::DeploymentResult& result);

// ParseScenario, env::EvaluateDeployment with the SPEC constants (env::SwarmConfig{}), then
// ResultToJson. Errors: InvalidArgument with a one-line message naming the problem.
absl::StatusOr<std::string> EvaluateScenarioJson(const std::string& json_text);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_SCENARIO_H_
