// Issue 13 item 4: an embedded env step (the env's step and every agent's action and stored
// transition) allocates nothing once its workspaces are warm, for every G-MAPPO method and the
// paper's sizes. Counted by interposing malloc (bench/alloc_counter.cc); a Matrix temporary
// added anywhere on the step's path makes this fail. Rounds still allocate (their summaries, the
// uploads, the new actor): the counts are in docs/performance.md, not asserted.
#include <gtest/gtest.h>

#include "bench/hot_path_allocations.h"
#include "core/env/task_chain.h"

namespace scfl::bench {
namespace {

TEST(HotPathAllocations, AnEnvStepAllocatesNothing) {
  experiment::RunOptions o;  // paper.yaml's sizes: N = 4, interval 50, 128 x 128 networks
  o.chain.phases = {env::UrbanPhase(100, 2)};
  o.seed = 3;
  for (const char* method : {"scfl", "fed_mappo", "scfl_no_temporal"}) {
    SCOPED_TRACE(method);
    absl::StatusOr<HotPathAllocations> a =
        CountHotPathAllocations(o, *experiment::FindMethod(method));
    ASSERT_TRUE(a.ok()) << a.status();
    EXPECT_EQ(a->steps.segments, 196);  // episode 1: 4 intervals x 49 (a first step follows a round)
    EXPECT_EQ(a->steps.calls, 0u);
    EXPECT_EQ(a->steps.bytes, 0u);
    // The rounds are counted, and do allocate (so the counter sees Eigen's and new's allocations).
    EXPECT_EQ(a->rounds.segments, 40);
    EXPECT_GT(a->rounds.calls, 0u);
  }
}

}  // namespace
}  // namespace scfl::bench
