// The sweep's schedule for its makespan (docs/experiments.md, "Order and ETA"): every run gets an
// expected wall time from a cost model of its config (method, M, N, episodes, horizon,
// evaluation), scaled by the run times recorded in the sweep folder; the runs start longest
// first and the ETA is the list schedule of what is left on --jobs slots.
//
// The model, in seconds (T phases p with E_p episodes and M_p users, horizon H, N UAVs,
// evaluation.episodes V, P = 2 policies evaluated for a method that learns, 1 for K-means):
//   model = kRunOverheadS
//         + sum_p E_p * H * N * (learn_us + M_p * kEnvUsPerUavUser) / 1e6          (training)
//         + sum_p T * V * H * P * N * (infer_us + M_p * kEnvUsPerUavUser) / 1e6    (evaluation)
// with learn_us and infer_us per UAV-step by the method's learner (CostOf). The expected time is
// factor * model: the factor is (sum of recorded seconds) / (sum of their model seconds) over the
// recorded runs of the same method, else over all recorded runs, else 1. A record is the
// `seconds` of a run folder's sweep-done.json (a run that ran from its start, not a resumed one)
// in the sweep folder, by this sweep or an earlier one, with the model of its own config.yaml.
#ifndef SCFL_CLI_SWEEP_SCHEDULE_H_
#define SCFL_CLI_SWEEP_SCHEDULE_H_

#include <map>
#include <string>
#include <vector>

#include "core/experiment/config.h"
#include "core/experiment/method.h"

namespace scfl::cli {

// Per UAV-step costs of a learner kind, in microseconds (measured on paper.yaml's sizes here,
// 2026-12: a G-MAPPO paper run ~20 s, Fed-MADDPG ~145 s, K-means ~1.3 s).
struct LearnerCost {
  double learn_us;  // a training step: act, store, and the learner's share of the updates
  double infer_us;  // an evaluation step: act only
};
inline constexpr LearnerCost kMappoCost{85.0, 6.0};
inline constexpr LearnerCost kMaddpgCost{600.0, 6.0};
inline constexpr LearnerCost kKmeansCost{0.5, 0.5};
inline constexpr double kEnvUsPerUavUser = 0.025;  // the env: channel, SINR, association
inline constexpr double kRunOverheadS = 0.3;       // process start, config, files

LearnerCost CostOf(experiment::LearnerKind kind);

// The model above of one run's config.
double ModelSeconds(const experiment::RunConfig& config, const experiment::MethodSpec& method);

// Recorded (model, measured) seconds per method; Factor as above.
class CostCalibration {
 public:
  void Add(const std::string& method, double model_s, double measured_s);
  double Factor(const std::string& method) const;
  int records() const { return records_; }

 private:
  std::map<std::string, std::pair<double, double>> by_method_;  // sum model, sum measured
  double model_ = 0, measured_ = 0;
  int records_ = 0;
};

// The records of every run folder of `sweep_dir` (sweep-done.json with `seconds`, not resumed).
CostCalibration ReadRecordedTimes(const std::string& sweep_dir);

// Indices of `expected` (seconds) longest first; equal times keep their order.
std::vector<size_t> LongestFirst(const std::vector<double>& expected);

// The makespan of a list schedule on `jobs` slots: slots busy for `running_left` seconds (one
// entry per running run; negative counts as 0), then `queued` in order, each on the slot free
// first. The sweep's ETA.
double ListScheduleMakespan(const std::vector<double>& running_left,
                            const std::vector<double>& queued, int jobs);

}  // namespace scfl::cli

#endif  // SCFL_CLI_SWEEP_SCHEDULE_H_
