// `scfl eval-run` (old name `scfl eval`, an alias): frozen-policy evaluation of a saved run (SPEC 9, core/experiment/evaluation.h).
//
//   scfl eval-run --run DIR [--checkpoint TASK] [--phase NAME] [--episodes 10] [--sampled]
//             [--untrained] [--out FILE]
//
// Reads DIR/config.yaml and DIR/checkpoints/TASK.ckpt (default: the chain's last task, the final
// policy), evaluates the policy with no learning on the evaluation episodes of every phase (or only
// NAME), greedy unless --sampled, and writes evaluations.csv rows (EvaluationsCsvHeader) to stdout
// or FILE. --untrained evaluates the run's initial policy instead (the paired control; after_task
// "initial"). Methods that learn nothing (K-means) need no checkpoint.
#ifndef SCFL_CLI_EVAL_H_
#define SCFL_CLI_EVAL_H_

#include <iosfwd>
#include <string>

namespace scfl::cli {

struct EvalOptions {
  std::string run_dir;
  std::string checkpoint;  // task name; empty = the chain's last task
  std::string phase;       // empty = every phase
  int episodes = 10;
  bool sampled = false;
  bool untrained = false;
  std::string out_path;    // empty = `out`
};

// Returns 0 and writes the CSV; on an error writes one line "scfl eval-run: <problem>" to `err`,
// nothing to the output, and returns 2 (bad input) or 1 (the evaluation failed).
int RunEval(const EvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace scfl::cli

#endif  // SCFL_CLI_EVAL_H_
