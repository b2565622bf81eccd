#include "bench/hot_path_allocations.h"

#include <algorithm>
#include <memory>
#include <string>

#include "bench/alloc_counter.h"
#include "core/experiment/embedded.h"
#include "core/experiment/loop.h"

namespace scfl::bench {

absl::StatusOr<HotPathAllocations> CountHotPathAllocations(const experiment::RunOptions& options,
                                                           const experiment::MethodSpec& method) {
  absl::StatusOr<std::unique_ptr<experiment::EmbeddedRun>> run =
      experiment::EmbeddedRun::Create(options, method);
  if (!run.ok()) return run.status();
  enum class Hook { kNone, kStep, kRound, kAdvantages };
  HotPathAllocations out;
  Hook last = Hook::kNone;
  int episode_now = 0;
  AllocationCount mark = Allocations();
  auto add = [](AllocationTally& t, uint64_t calls, uint64_t bytes) {
    ++t.segments;
    t.calls += calls;
    t.bytes += bytes;
    t.max_calls = std::max(t.max_calls, calls);
  };
  // Closes the segment that began at the previous hook; `now` is the hook that ends it.
  auto segment = [&](Hook now, int episode) {
    const AllocationCount a = Allocations();
    const uint64_t calls = a.calls - mark.calls, bytes = a.bytes - mark.bytes;
    if (episode >= 1) {
      if (last == Hook::kStep && now == Hook::kStep) add(out.steps, calls, bytes);
      if ((last == Hook::kRound || last == Hook::kAdvantages) && now == Hook::kRound) {
        add(out.rounds, calls, bytes);
      }
    }
    last = now;
    mark = Allocations();  // the tally's own work is not counted
  };
  experiment::LoopHooks hooks;
  hooks.on_step = [&](int episode, int) {
    episode_now = episode;
    segment(Hook::kStep, episode);
  };
  hooks.on_round = [&](int episode, const std::string&, const experiment::RoundSummary&) {
    segment(Hook::kRound, episode);
    return absl::OkStatus();
  };
  hooks.on_advantages = [&](const experiment::AdvantageSummary&) {
    segment(Hook::kAdvantages, episode_now);
  };
  if (absl::Status s = (*run)->Run(hooks); !s.ok()) return s;
  return out;
}

}  // namespace scfl::bench
