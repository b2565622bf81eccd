// A config that passes every range check may still not fit in memory (`actor_hidden: [100000,
// 100000]` is 10^10 parameters; `num_users: 100000000` is gigabytes per step). Such a config is
// refused up front, naming the key, instead of failing with std::bad_alloc after the run folder
// was created (or, in a service, half-way through Configure).
//
// The estimate is an upper-bound-shaped sum of the big allocations of one process that hosts the
// whole run (the embedded mode; each service holds a part of it), in bytes:
//   G-MAPPO  actor of P_a parameters: the GBS's copy, its gradient and Adam moments, the anchors
//            (float32, one per task) and the EWC tasks (theta*, F), and per UAV a copy plus the
//            objective-wise PPO workspace (K gradients): s P_a (6 + 2 T_n + N (2 + 2 K)) with
//            T_n the chain's tasks; critic of P_c parameters: s P_c 6; the activations of a
//            forward / backward pass over an interval's N T samples: 4 s N T sum(widths);
//   Fed-MADDPG  its actors and critic with targets and Adam moments: 5 s (N P_ma + P_mc), the
//            replay buffer: capacity (2 |s| + 2 N |o| + N + 2) s, the activations of a batch;
//   users    every step's channel and association work per user and node: 16 x 8 M (N + 1) of the
//            largest phase's M, plus the frozen evaluation's copy of the env;
// with s = sizeof(nn::Scalar). What dominates is named.
#ifndef SCFL_CORE_EXPERIMENT_MEMORY_BUDGET_H_
#define SCFL_CORE_EXPERIMENT_MEMORY_BUDGET_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"

namespace scfl::experiment {

struct RunConfig;  // core/experiment/config.h

struct MemoryEstimate {
  double bytes = 0;      // the whole estimate
  double largest = 0;    // the largest contribution
  std::string key;       // the config key behind it, e.g. "training.actor_hidden"
  std::string what;      // what it is, e.g. "the actor's 1.0e+10 parameters"
};

// Returns the estimate above for `config` (its method decides G-MAPPO or Fed-MADDPG parts).
MemoryEstimate EstimateMemory(const RunConfig& config);

// The budget a run may use: the machine's physical memory (sysconf), or 16 GiB when unknown.
double MemoryBudgetBytes();

// OK, or InvalidArgument "KEY: <what> need about X GiB, more than the Y GiB this machine has
// (the estimate: core/experiment/memory_budget.h)" when EstimateMemory exceeds `budget_bytes`.
absl::Status CheckMemoryBudget(const RunConfig& config, double budget_bytes = MemoryBudgetBytes());

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_MEMORY_BUDGET_H_
