#include "cli/evaluate.h"

#include <iostream>
#include <iterator>

namespace scfl::cli {

int RunEvaluate(std::istream& in, std::ostream& out, std::ostream& err) {
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  absl::StatusOr<std::string> result = experiment::EvaluateScenarioJson(text);
  if (!result.ok()) {
    err << "scfl eval-scenario: " << result.status().message() << "\n";
    return 2;
  }
  out << *result << "\n";
  return 0;
}

}  // namespace scfl::cli
