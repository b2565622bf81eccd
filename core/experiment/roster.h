// Quorum and rejoin (docs/reliability.md, "Quorum and rejoin"; Flower's min_available_clients /
// accept_failures are the reference): which of the N agents take part in the running interval.
//
// The training loop (core/experiment/loop.h) calls the present agents only. An agent whose call
// fails (the gRPC binding: its learner died, stopped answering or missed its deadline,
// federation.learner_deadline_s) drops out: it is absent for the rest of the interval, the env
// takes the hover action for its UAV, and the interval's merges (GDPO statistics, critic fit,
// rounds, the task end's Fishers) are over the agents that answered. At the start of every
// interval an absent agent that is reachable again rejoins: it gets the current global actor
// (FederationService.Join), starts afresh (empty interval, fresh random streams) and is counted
// from that interval on. While at least `quorum` agents are present the run goes on; below, the
// loop stops with QuorumLost (the run is resumable from its last resume state).
//
// Thread safety: none (the loop owns its roster).
#ifndef SCFL_CORE_EXPERIMENT_ROSTER_H_
#define SCFL_CORE_EXPERIMENT_ROSTER_H_

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"

namespace scfl::experiment {

// An agent that did not answer a call, and why (the call's error, with the peer named).
struct Dropout {
  int id = 0;
  absl::Status why;
};
using Dropouts = std::vector<Dropout>;

// The values some agents gave: values[j] is agent ids[j]'s; ids ascending and distinct.
template <typename T>
struct PerAgent {
  std::vector<int> ids;
  std::vector<T> values;
  int size() const { return static_cast<int>(ids.size()); }
};

class Roster {
 public:
  // Every one of the `num_agents` agents present; `quorum` in [1, num_agents].
  Roster(int num_agents, int quorum);

  int num_agents() const { return static_cast<int>(present_.size()); }
  int quorum() const { return quorum_; }
  bool present(int id) const { return present_[id]; }
  int num_present() const { return num_present_; }
  // Ascending. Kept up to date by Drop and Join (the loop passes it to every call of every round,
  // so it is not rebuilt each time); valid until the next Drop or Join.
  const std::vector<int>& present_ids() const { return present_ids_; }
  std::vector<int> absent_ids() const;   // ascending
  // The presence of every agent, by id.
  const std::vector<bool>& presence() const { return present_; }

  // Marks agent `id` absent / present (no-op when it already is). REQUIRES: id in [0, N).
  void Drop(int id);
  void Join(int id);

  // OK while at least `quorum` agents are present, else QuorumLost for `call` with `dropped`
  // (the agents the call lost, already dropped).
  absl::Status CheckQuorum(std::string_view call, int episode, const Dropouts& dropped) const;

 private:
  std::vector<bool> present_;
  std::vector<int> present_ids_;  // the ids i with present_[i], ascending
  int num_present_ = 0;
  int quorum_ = 1;
};

// The status of a run stopped below its quorum: Unavailable, with a payload IsQuorumLost finds,
// and a message naming the call, how many agents are present against the quorum and why the last
// ones dropped out, e.g. "quorum lost in rollout of episode 3: 3 of 4 learners present, the
// quorum is 4 (federation.quorum); learner 2 dropped out: <its call's error>".
absl::Status QuorumLost(std::string_view call, int episode, int present, int num_agents, int quorum,
                        const Dropouts& dropped);
bool IsQuorumLost(const absl::Status& status);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_ROSTER_H_
