#include "core/experiment/memory_budget.h"

#include <unistd.h>

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "core/experiment/method.h"
#include "core/experiment/strategy.h"
#include "core/nn/types.h"

namespace scfl::experiment {
namespace {

// Parameters of an MLP in -> hidden... -> out (weights and biases), in double to survive 10^10.
double MlpParams(double in, const std::vector<int>& hidden, double out) {
  double params = 0, prev = in;
  for (int h : hidden) {
    params += (prev + 1) * h;
    prev = h;
  }
  return params + (prev + 1) * out;
}

double SumWidths(const std::vector<int>& hidden, double in, double out) {
  double w = in + out;
  for (int h : hidden) w += h;
  return w;
}

struct Part {
  double bytes;
  std::string key;
  std::string what;
};

}  // namespace

MemoryEstimate EstimateMemory(const RunConfig& c) {
  const RunOptions& o = c.run;
  const double s = sizeof(nn::Scalar);
  const double n = o.env.num_uavs;
  const double k = env::kNumObjectives;
  const double obs = env::ObservationSize(o.env);
  const double state = env::StateSize(o.env);
  const double tasks = static_cast<double>(o.chain.phases.size());
  std::vector<Part> parts;
  const absl::StatusOr<MethodSpec> method = FindMethod(c.method);
  const bool mappo = !method.ok() || UsesAgents(*method);
  const bool maddpg = method.ok() && !UsesAgents(*method) && Learns(*method);
  if (mappo) {
    const double pa = MlpParams(obs, o.actor_hidden, env::kNumActions);
    parts.push_back({s * pa * (6 + 2 * tasks + n * (2 + 2 * k)) + 4 * pa * tasks,
                     "training.actor_hidden", absl::StrFormat("the actor's %.3g parameters", pa)});
    const double pc = MlpParams(state + n, o.critic_hidden, k);
    parts.push_back({s * pc * 6, "training.critic_hidden",
                     absl::StrFormat("the critic's %.3g parameters", pc)});
    const double samples = n * std::max(o.interval, o.critic_minibatch);
    parts.push_back({4 * s * samples *
                         std::max(SumWidths(o.actor_hidden, obs, 7), SumWidths(o.critic_hidden, state + n, k)),
                     "training.interval",
                     absl::StrFormat("the activations of %.3g samples", samples)});
  }
  if (maddpg) {
    const baselines::FedMaddpgOptions& m = o.maddpg;
    const double pa = MlpParams(obs, m.actor_hidden, env::kNumActions);
    const double pc = MlpParams(state + n * env::kNumActions, m.critic_hidden, 1);
    parts.push_back({5 * s * n * pa, "maddpg.actor_hidden",
                     absl::StrFormat("the Fed-MADDPG actors' %.3g parameters", n * pa)});
    parts.push_back({5 * s * pc, "maddpg.critic_hidden",
                     absl::StrFormat("the Fed-MADDPG critic's %.3g parameters", pc)});
    parts.push_back({s * m.replay_capacity * (2 * state + 2 * n * obs + n + 2),
                     "maddpg.replay_capacity",
                     absl::StrFormat("a replay buffer of %d transitions", m.replay_capacity)});
    parts.push_back({4 * s * m.batch_size * n *
                         std::max(SumWidths(m.actor_hidden, obs, 7),
                                  SumWidths(m.critic_hidden, state + n * 7, 1)),
                     "maddpg.batch_size", absl::StrFormat("the activations of batches of %d", m.batch_size)});
  }
  double users = 0;
  size_t largest_phase = 0;
  for (size_t i = 0; i < o.chain.phases.size(); ++i) {
    if (o.chain.phases[i].users.num_users > users) {
      users = o.chain.phases[i].users.num_users;
      largest_phase = i;
    }
  }
  parts.push_back({2 * 16 * 8 * users * (n + 1),
                   absl::StrCat("chain.", largest_phase, ".users.num_users"),
                   absl::StrFormat("%.3g users", users)});
  MemoryEstimate e;
  for (const Part& p : parts) {
    e.bytes += p.bytes;
    if (p.bytes > e.largest) {
      e.largest = p.bytes;
      e.key = p.key;
      e.what = p.what;
    }
  }
  return e;
}

double MemoryBudgetBytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES);
  const long page = ::sysconf(_SC_PAGESIZE);
  if (pages > 0 && page > 0) return static_cast<double>(pages) * static_cast<double>(page);
  return 16.0 * (1ULL << 30);
}

absl::Status CheckMemoryBudget(const RunConfig& config, double budget_bytes) {
  const MemoryEstimate e = EstimateMemory(config);
  if (e.bytes <= budget_bytes) return absl::OkStatus();
  const double gib = 1ULL << 30;
  return absl::InvalidArgumentError(absl::StrFormat(
      "%s: %s need about %.3g GiB (the run about %.3g GiB), more than the %.3g GiB this machine "
      "has (the estimate: core/experiment/memory_budget.h)",
      e.key, e.what, e.largest / gib, e.bytes / gib, budget_bytes / gib));
}

}  // namespace scfl::experiment
