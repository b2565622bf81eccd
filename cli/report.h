// `scfl report SWEEP_DIR`: the paper's Section VI from a sweep folder (docs/experiments.md), or the
// same tables of one run folder (SWEEP_DIR holds config.yaml and no sweep.json: that one run).
//
// Reads the run folders (SWEEP_DIR/sweep.json names them, and when it has no grid, any other
// finished run folder there, from an earlier sweep into the same folder, is added; without
// sweep.json every subfolder with a config.yaml), writes tidy CSVs into SWEEP_DIR/tidy/, SWEEP_DIR/report.md, and the figures (PNG and
// SVG, SWEEP_DIR/figures/) with scripts/figures.py when a python3 with matplotlib is found:
//   tidy/runs.csv              every run: ok, missing or corrupt (with the reason)
//   tidy/episodes.csv          every training episode of every run (point, method, seed, ...)
//   tidy/convergence.csv       Fig. 4: per point, method and episode, mean and 95 % t half-width over seeds
//   tidy/evaluations.csv       per run, after_task, phase and policy: the mean over evaluation episodes
//   tidy/cl_matrix.csv         R[i][j] (trained policy) per point, method and KPI, over seeds
//   tidy/cl_summary.csv        BWT and forgetting per point, method and KPI, over seeds
//   tidy/terminal.csv          Fig. 5: the last phase's last `terminal_episodes` training episodes
//   tidy/self_degradation.csv  Fig. 6: R[last][first] - R[first][first] (frozen evaluations)
//   tidy/paired.csv            each method minus the reference (scfl) per seed: mean and interval
// A missing or corrupt run is named (stderr, runs.csv, report.md) and the rest is reported.
//
// Definitions (per seed first, then mean and 95 % t-interval over seeds): R[i][j] = mean KPI over
// the evaluation episodes of phase j of the policy saved after task i; with T tasks,
// BWT = mean_{j<T-1} (R[T-1][j] - R[j][j]), forgetting = mean_{j<T-1} (max_{l=j..T-2} R[l][j] - R[T-1][j]).
#ifndef SCFL_CLI_REPORT_H_
#define SCFL_CLI_REPORT_H_

#include <iosfwd>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace scfl::cli {

struct ReportOptions {
  std::string sweep_dir;
  std::string reference = "scfl";   // paired differences: each method minus this one
  int terminal_episodes = 10;       // SPEC 9: Fig. 5 is the mean of the Rural phase's last 10
  std::string python;               // interpreter for the figures; "" = the first with matplotlib
  std::string figures_script;       // "" = scripts/figures.py of the source tree
  bool no_figures = false;
  bool quiet = false;               // no summary table on stdout
};

// Mean and 95 % t half-width (Student t, n - 1 degrees of freedom) of `values`; half = NaN for n < 2.
struct Interval {
  int n = 0;
  double mean = 0;
  double half = 0;
};
Interval TInterval(const std::vector<double>& values);
// The two-sided 95 % Student t quantile (t_{0.975, df}); the table of scripts/learning_report.py.
double T975(int df);

// BWT and forgetting of one T x T matrix R[i][j] (higher is better), as defined above.
double BackwardTransfer(const std::vector<std::vector<double>>& r);
double Forgetting(const std::vector<std::vector<double>>& r);

// `scfl report`. Returns 0 when every run was read, 1 when some were missing or corrupt (the rest
// is reported all the same), 2 for bad input.
int RunReport(const ReportOptions& options, std::ostream& out, std::ostream& err);

CLI::App* AddReportCommand(CLI::App& app, ReportOptions* options);

}  // namespace scfl::cli

#endif  // SCFL_CLI_REPORT_H_
