// The heap allocations of an embedded run's hot path, per env step and per federated round
// (issue 13 item 4), counted by bench/alloc_counter.cc: the allocations between two consecutive
// on_step hooks are one env step with the agents' actions and stored transitions; those between
// two on_round hooks (or the critic fit's on_advantages and the interval's first round) are one
// federated round (the agents' updates, the GBS's round, the broadcast). Episode 0 warms the
// workspaces up and is not counted. Used by scfl-bench (EmbeddedAllocations) and by
// tests/alloc (which asserts that a step allocates nothing).
#ifndef SCFL_BENCH_HOT_PATH_ALLOCATIONS_H_
#define SCFL_BENCH_HOT_PATH_ALLOCATIONS_H_

#include <cstdint>

#include "absl/status/statusor.h"
#include "core/experiment/method.h"
#include "core/experiment/run_options.h"

namespace scfl::bench {

struct AllocationTally {
  int segments = 0;        // steps or rounds counted
  uint64_t calls = 0;      // allocations in all of them
  uint64_t bytes = 0;      // bytes they asked for
  uint64_t max_calls = 0;  // allocations of the worst one
  double CallsPer() const { return segments > 0 ? static_cast<double>(calls) / segments : 0.0; }
  double BytesPer() const { return segments > 0 ? static_cast<double>(bytes) / segments : 0.0; }
};

struct HotPathAllocations {
  AllocationTally steps, rounds;
};

// Runs `options`' chain for `method` embedded and tallies its steps' and rounds' allocations.
// REQUIRES: the executable links bench/alloc_counter.cc. Errors: the run's.
absl::StatusOr<HotPathAllocations> CountHotPathAllocations(const experiment::RunOptions& options,
                                                           const experiment::MethodSpec& method);

}  // namespace scfl::bench

#endif  // SCFL_BENCH_HOT_PATH_ALLOCATIONS_H_
