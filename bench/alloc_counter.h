// Counts the heap allocations of this process (scfl-bench replaces the global operator new with a
// counting one, bench/alloc_counter.cc): what the allocation benchmarks report per env step and
// per federated round (issue 13, "nothing allocated per round or step on the hot path").
#ifndef SCFL_BENCH_ALLOC_COUNTER_H_
#define SCFL_BENCH_ALLOC_COUNTER_H_

#include <cstdint>

namespace scfl::bench {

struct AllocationCount {
  uint64_t calls = 0;  // operator new calls, every thread
  uint64_t bytes = 0;  // bytes they asked for
};

// The allocations since the process started.
AllocationCount Allocations();

}  // namespace scfl::bench

#endif  // SCFL_BENCH_ALLOC_COUNTER_H_
