#include "core/experiment/roster.h"

#include <algorithm>

#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"

namespace scfl::experiment {
namespace {

constexpr char kQuorumLostUrl[] = "type.scfl/scfl.experiment.QuorumLost";

}  // namespace

Roster::Roster(int num_agents, int quorum)
    : present_(std::max(0, num_agents), true),
      num_present_(std::max(0, num_agents)),
      quorum_(std::clamp(quorum, 1, std::max(1, num_agents))) {
  present_ids_.reserve(present_.size());
  for (int i = 0; i < static_cast<int>(present_.size()); ++i) present_ids_.push_back(i);
}

std::vector<int> Roster::absent_ids() const {
  std::vector<int> out;
  for (int i = 0; i < num_agents(); ++i) {
    if (!present_[i]) out.push_back(i);
  }
  return out;
}

void Roster::Drop(int id) {
  if (!present_[id]) return;
  present_[id] = false;
  --num_present_;
  present_ids_.erase(std::find(present_ids_.begin(), present_ids_.end(), id));
}

void Roster::Join(int id) {
  if (present_[id]) return;
  present_[id] = true;
  ++num_present_;
  present_ids_.insert(std::lower_bound(present_ids_.begin(), present_ids_.end(), id), id);
}

absl::Status Roster::CheckQuorum(std::string_view call, int episode,
                                 const Dropouts& dropped) const {
  if (num_present_ >= quorum_) return absl::OkStatus();
  return QuorumLost(call, episode, num_present_, num_agents(), quorum_, dropped);
}

absl::Status QuorumLost(std::string_view call, int episode, int present, int num_agents, int quorum,
                        const Dropouts& dropped) {
  std::string message =
      absl::StrCat("quorum lost in ", std::string(call), " of episode ", episode, ": ", present, " of ",
                   num_agents, " learners present, the quorum is ", quorum, " (federation.quorum)");
  for (const Dropout& d : dropped) {
    absl::StrAppend(&message, "; learner ", d.id, " dropped out: ", d.why.message());
  }
  absl::Status s = absl::UnavailableError(message);
  s.SetPayload(kQuorumLostUrl, absl::Cord("1"));
  return s;
}

bool IsQuorumLost(const absl::Status& status) {
  return status.GetPayload(kQuorumLostUrl).has_value();
}

}  // namespace scfl::experiment
