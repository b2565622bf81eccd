#include "core/env/task_chain.h"

#include <set>

#include "absl/strings/str_cat.h"

namespace scfl::env {

int TaskChain::total_episodes() const {
  int total = 0;
  for (const auto& p : phases) total += p.episodes;
  return total;
}

int TaskChain::PhaseOf(int episode) const {
  for (size_t i = 0; i < phases.size(); ++i) {
    if (episode < phases[i].episodes) return static_cast<int>(i);
    episode -= phases[i].episodes;
  }
  return static_cast<int>(phases.size()) - 1;
}

int TaskChain::EpisodeInPhase(int episode) const {
  for (const auto& p : phases) {
    if (episode < p.episodes) return episode;
    episode -= p.episodes;
  }
  return episode;
}

namespace {
PhaseSpec MakePhase(const char* name, UserLayout layout, const char* environment, int m, int episodes) {
  PhaseSpec p;
  p.name = name;
  p.users.layout = layout;
  p.users.num_users = m;
  p.environment = environment;
  p.episodes = episodes;
  return p;
}
}  // namespace

PhaseSpec UrbanPhase(int m, int episodes) { return MakePhase("urban", UserLayout::kUrban, "urban", m, episodes); }
PhaseSpec SuburbanPhase(int m, int episodes) {
  return MakePhase("suburban", UserLayout::kSuburban, "suburban", m, episodes);
}
PhaseSpec RuralPhase(int m, int episodes) { return MakePhase("rural", UserLayout::kRural, "suburban", m, episodes); }

TaskChain DefaultTaskChain(int m, int episodes) {
  return TaskChain{{UrbanPhase(m, episodes), SuburbanPhase(m, episodes), RuralPhase(m, episodes)}};
}

absl::Status Validate(const TaskChain& chain) {
  if (chain.phases.empty()) return absl::InvalidArgumentError("phases: at least one phase is required");
  std::set<std::string> names;
  for (const auto& p : chain.phases) {
    if (auto s = Validate(p); !s.ok()) return s;
    if (!names.insert(p.name).second)
      return absl::InvalidArgumentError(absl::StrCat("phases: the name \"", p.name, "\" is used twice"));
  }
  return absl::OkStatus();
}

}  // namespace scfl::env
