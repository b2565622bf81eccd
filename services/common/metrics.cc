#include "services/common/metrics.h"

#include <map>
#include <numeric>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/env/swarm_env.h"
#include "absl/synchronization/mutex.h"
#include "prometheus/counter.h"
#include "prometheus/family.h"
#include "prometheus/gauge.h"
#include "prometheus/histogram.h"
#include "prometheus/text_serializer.h"

namespace scfl::services {
namespace {

using prometheus::Counter;
using prometheus::Family;
using prometheus::Gauge;
using prometheus::Histogram;

// Env steps take tens of microseconds (M = 100) to a few milliseconds (large M).
const Histogram::BucketBoundaries& EnvStepBuckets() {
  static const Histogram::BucketBoundaries b = {5e-6,   1e-5,   2.5e-5, 5e-5, 1e-4, 2.5e-4,
                                                5e-4,   1e-3,   2.5e-3, 5e-3, 1e-2, 2.5e-2,
                                                5e-2,   1e-1};
  return b;
}

// RPCs: from an in-process call (microseconds) to a barrier wait or a critic fit (seconds).
const Histogram::BucketBoundaries& RpcBuckets() {
  static const Histogram::BucketBoundaries b = {1e-5,   2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4,
                                                1e-3,   2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2,
                                                1e-1,   2.5e-1, 5e-1, 1.0,  2.5,    5.0,
                                                10.0,   30.0};
  return b;
}

Family<Gauge>& G(prometheus::Registry& r, const char* name, const char* help) {
  return prometheus::BuildGauge().Name(name).Help(help).Register(r);
}
Family<Counter>& C(prometheus::Registry& r, const char* name, const char* help) {
  return prometheus::BuildCounter().Name(name).Help(help).Register(r);
}
Family<Histogram>& H(prometheus::Registry& r, const char* name, const char* help) {
  return prometheus::BuildHistogram().Name(name).Help(help).Register(r);
}

}  // namespace

struct Metrics::Families {
  explicit Families(prometheus::Registry& r)
      : episode_throughput(G(r, "scfl_episode_throughput_mbps",
                             "Last finished episode's mean sum of user rates, Mbit/s")),
        episode_jfi_rate(G(r, "scfl_episode_jfi_rate",
                           "Last finished episode's mean Jain index of the user rates, 0 to 1")),
        episode_jfi_load(G(r, "scfl_episode_jfi_load",
                           "Last finished episode's mean Jain index of the per-node loads, 0 to 1")),
        episode_coverage(G(r, "scfl_episode_coverage_ratio",
                           "Last finished episode's mean share of users at or above R_min, 0 to 1")),
        episode_min_qos(G(r, "scfl_episode_min_qos_mbps",
                          "Last finished episode's mean smallest user rate, Mbit/s")),
        episode_reward(G(r, "scfl_episode_reward",
                         "Last finished episode's total reward, sum over steps and UAVs of w.r_i")),
        episode_energy(G(r, "scfl_episode_energy_joules",
                         "Last finished episode's UAV energy (propulsion + transmit), joules")),
        episode_violations(G(r, "scfl_episode_violations",
                             "Last finished episode's C1/C2 clips plus C3 cancellations")),
        episode_index(G(r, "scfl_episode_index",
                        "0-based chain index of the last finished episode of the phase")),
        episodes(C(r, "scfl_episodes_total", "Episodes finished")),
        steps_per_second(G(r, "scfl_run_steps_per_second",
                           "Env steps per second of wall time over the last finished episode")),
        rounds(C(r, "scfl_federation_rounds_total", "Federated rounds applied by the GBS")),
        conflicting_pairs(C(r, "scfl_stage1_conflicting_pairs_total",
                            "Objective-gradient pairs with a negative dot product before Stage 1, "
                            "summed over clients and rounds")),
        conflicts_resolved(C(r, "scfl_stage1_conflicts_resolved_total",
                             "Stage 1 conflict projections (eq. 18), summed over clients and rounds")),
        projections(C(r, "scfl_stage3_projections_total",
                      "Stage 3 temporal projections (or active anchor constraints) applied")),
        cosine_weight(G(r, "scfl_cosine_weight",
                        "Aggregation weight of a client in the last round (eq. 21, or 1/N)")),
        client_grad_norm(G(r, "scfl_client_grad_norm",
                           "L2 norm of a client's uploaded gradient in the last round")),
        aggregate_grad_norm(G(r, "scfl_aggregate_grad_norm",
                              "L2 norm of the aggregated gradient after Stages 1 and 2, last round")),
        policy_entropy(G(r, "scfl_policy_entropy_nats",
                         "Mean over clients of the policy entropy on their last round's minibatch, "
                         "nats")),
        critic_value_loss(G(r, "scfl_critic_value_loss",
                            "Vector value loss of the GBS critic on the last interval, before or "
                            "after its fit (label when)")),
        critic_explained_variance(G(r, "scfl_critic_explained_variance",
                                    "Explained variance of a critic head on the last interval before "
                                    "its fit, 1 - Var(R - V)/Var(R); 1 is perfect, <= 0 no better "
                                    "than a constant")),
        anchor_memory(G(r, "scfl_anchor_memory_size",
                        "Anchor gradients in the Stage 3 memory after the last task end")),
        ewc_tasks(G(r, "scfl_ewc_tasks", "Tasks consolidated into the EWC penalty")),
        task_ends(C(r, "scfl_task_ends_total", "Task boundaries closed by the GBS")),
        env_steps_family(C(r, "scfl_env_steps_total", "Env steps taken")),
        env_step_duration_family(H(r, "scfl_env_step_duration_seconds",
                                   "Wall time of one env step (dynamics, network, rewards), seconds")),
        rpc_duration(H(r, "scfl_rpc_duration_seconds",
                       "Server-side latency of a served RPC (one message of a stream), seconds")),
        rpc_errors(C(r, "scfl_rpc_errors_total", "Served RPCs (stream messages) that failed")),
        env_steps(env_steps_family.Add({})),
        env_step_duration(env_step_duration_family.Add({}, EnvStepBuckets())) {}

  Family<Gauge>& episode_throughput;
  Family<Gauge>& episode_jfi_rate;
  Family<Gauge>& episode_jfi_load;
  Family<Gauge>& episode_coverage;
  Family<Gauge>& episode_min_qos;
  Family<Gauge>& episode_reward;
  Family<Gauge>& episode_energy;
  Family<Gauge>& episode_violations;
  Family<Gauge>& episode_index;
  Family<Counter>& episodes;
  Family<Gauge>& steps_per_second;
  Family<Counter>& rounds;
  Family<Counter>& conflicting_pairs;
  Family<Counter>& conflicts_resolved;
  Family<Counter>& projections;
  Family<Gauge>& cosine_weight;
  Family<Gauge>& client_grad_norm;
  Family<Gauge>& aggregate_grad_norm;
  Family<Gauge>& policy_entropy;
  Family<Gauge>& critic_value_loss;
  Family<Gauge>& critic_explained_variance;
  Family<Gauge>& anchor_memory;
  Family<Gauge>& ewc_tasks;
  Family<Counter>& task_ends;
  Family<Counter>& env_steps_family;
  Family<Histogram>& env_step_duration_family;
  Family<Histogram>& rpc_duration;
  Family<Counter>& rpc_errors;
  Counter& env_steps;
  Histogram& env_step_duration;

  // Family::Add constructs a metric (for a histogram: its buckets) on every call before looking
  // the labels up, so the per-call RPC histograms are cached here, keyed "service\0method".
  absl::Mutex rpc_mu;
  std::map<std::string, Histogram*, std::less<>> rpc_histograms ABSL_GUARDED_BY(rpc_mu);
};

Metrics::Metrics()
    : registry_(std::make_shared<prometheus::Registry>()),
      families_(std::make_unique<Families>(*registry_)) {}

// Out of line: Families is incomplete in the header.
Metrics::~Metrics() = default;

void Metrics::RecordEpisode(const ::scfl::v1::EpisodeSummary& e, double steps_per_second) {
  const prometheus::Labels l = {{"method", e.method()}, {"phase", e.phase()}};
  Families& f = *families_;
  f.episode_throughput.Add(l).Set(e.kpis().throughput_mbps());
  f.episode_jfi_rate.Add(l).Set(e.kpis().jfi_rate());
  f.episode_jfi_load.Add(l).Set(e.kpis().jfi_load());
  f.episode_coverage.Add(l).Set(e.kpis().coverage());
  f.episode_min_qos.Add(l).Set(e.kpis().min_qos_mbps());
  f.episode_reward.Add(l).Set(e.total_reward());
  f.episode_energy.Add(l).Set(e.energy_j());
  f.episode_violations.Add(l).Set(e.violations());
  f.episode_index.Add(l).Set(e.episode());
  f.episodes.Add(l).Increment();
  f.steps_per_second.Add({{"method", e.method()}}).Set(steps_per_second);
}

void Metrics::RecordRound(std::string_view method, const ::scfl::v1::RoundSummary& round) {
  const prometheus::Labels l = {{"method", std::string(method)}};
  Families& f = *families_;
  f.rounds.Add(l).Increment();
  f.conflicting_pairs.Add(l).Increment(
      std::accumulate(round.conflicting_pairs().begin(), round.conflicting_pairs().end(), 0.0));
  f.conflicts_resolved.Add(l).Increment(
      std::accumulate(round.conflicts_resolved().begin(), round.conflicts_resolved().end(), 0.0));
  f.projections.Add(l).Increment(round.num_projections());
  for (int i = 0; i < round.client_ids_size(); ++i) {
    const prometheus::Labels lu = {{"method", std::string(method)},
                                   {"uav", absl::StrCat(round.client_ids(i))}};
    if (i < round.weights_size()) f.cosine_weight.Add(lu).Set(round.weights(i));
    if (i < round.client_grad_norms_size()) f.client_grad_norm.Add(lu).Set(round.client_grad_norms(i));
  }
  f.aggregate_grad_norm.Add(l).Set(round.g_agg_norm());
  if (round.entropies_size() > 0) {  // a round without diagnostics leaves the last value
    f.policy_entropy.Add(l).Set(
        std::accumulate(round.entropies().begin(), round.entropies().end(), 0.0) /
        round.entropies_size());
  }
}

void Metrics::RecordCriticFit(std::string_view method, double value_loss_before,
                              double value_loss_after,
                              const std::vector<double>& explained_variance) {
  Families& f = *families_;
  const std::string m(method);
  f.critic_value_loss.Add({{"method", m}, {"when", "before"}}).Set(value_loss_before);
  f.critic_value_loss.Add({{"method", m}, {"when", "after"}}).Set(value_loss_after);
  for (size_t k = 0; k < explained_variance.size(); ++k) {
    const std::string objective =
        k < static_cast<size_t>(env::kNumObjectives) ? env::kObjectiveNames[k] : std::to_string(k);
    f.critic_explained_variance.Add({{"method", m}, {"objective", objective}})
        .Set(explained_variance[k]);
  }
}

void Metrics::RecordTaskEnd(std::string_view method, int num_anchors, int ewc_tasks) {
  const prometheus::Labels l = {{"method", std::string(method)}};
  Families& f = *families_;
  f.anchor_memory.Add(l).Set(num_anchors);
  f.ewc_tasks.Add(l).Set(ewc_tasks);
  f.task_ends.Add(l).Increment();
}

void Metrics::RecordEnvStep(double seconds) {
  families_->env_steps.Increment();
  families_->env_step_duration.Observe(seconds);
}

void Metrics::RecordRpc(std::string_view service, std::string_view method, double seconds,
                        absl::StatusCode code) {
  Families& f = *families_;
  std::string key = std::string(service) + '\0' + std::string(method);
  Histogram* h = nullptr;
  {
    absl::MutexLock lock(&f.rpc_mu);
    auto it = f.rpc_histograms.find(key);
    if (it == f.rpc_histograms.end()) {
      h = &f.rpc_duration.Add({{"service", std::string(service)}, {"method", std::string(method)}},
                              RpcBuckets());
      f.rpc_histograms.emplace(std::move(key), h);
    } else {
      h = it->second;
    }
  }
  h->Observe(seconds);
  if (code != absl::StatusCode::kOk) {
    const std::string s(service), m(method);
    f.rpc_errors.Add({{"service", s}, {"method", m}, {"code", absl::StatusCodeToString(code)}})
        .Increment();
  }
}

std::string Metrics::Serialize() const {
  return prometheus::TextSerializer().Serialize(registry_->Collect());
}

}  // namespace scfl::services
