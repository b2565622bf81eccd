// `scfl demo`: the simulator demo behind `make run` until training lands: evaluates the example
// deployments and rolls a uniformly random policy through one Urban -> Suburban -> Rural chain.
#ifndef SCFL_CLI_DEMO_H_
#define SCFL_CLI_DEMO_H_

#include <cstdint>
#include <iosfwd>
#include <string>

namespace scfl::cli {

struct DemoOptions {
  std::string examples_dir = "configs/examples";
  uint64_t seed = 1;
  int num_users = 100;
  int episodes_per_phase = 1;
};

// Prints the demo to `out`; errors go to `err`. Returns a process exit code: 2 (one line on `err`)
// when examples_dir is not a folder or holds no *.json scenario, 1 when an example fails.
int RunDemo(const DemoOptions& options, std::ostream& out, std::ostream& err);

}  // namespace scfl::cli

#endif  // SCFL_CLI_DEMO_H_
