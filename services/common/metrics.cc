#include "services/common/metrics.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "core/common/version.h"
#include "core/env/swarm_env.h"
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

// One KPI of an episode: exported as a histogram scfl_episode_NAME (one observation per episode)
// and as a gauge scfl_last_episode_NAME (the last episode's value).
struct EpisodeKpi {
  const char* name;  // without the scfl_episode_ / scfl_last_episode_ prefix, with its unit
  const char* help;  // what one observation is
  Histogram::BucketBoundaries buckets;
  double (*value)(const ::scfl::v1::EpisodeSummary&);
};

// 1, 2.5, 5 x 10^k for k in [from, to).
Histogram::BucketBoundaries Decades(int from, int to) {
  Histogram::BucketBoundaries b;
  for (int k = from; k < to; ++k) {
    const double p = std::pow(10.0, k);
    b.insert(b.end(), {p, 2.5 * p, 5 * p});
  }
  b.push_back(std::pow(10.0, to));
  return b;
}

// 0.05, 0.10, ..., 1.0: a share or a Jain index.
Histogram::BucketBoundaries Unit() {
  Histogram::BucketBoundaries b;
  for (int i = 1; i <= 20; ++i) b.push_back(i / 20.0);
  return b;
}

constexpr double kBytesPerMbit = 1e6 / 8;

const std::vector<EpisodeKpi>& EpisodeKpis() {
  static const std::vector<EpisodeKpi> kpis = {
      {"throughput_bytes_per_second",
       "Episode's mean sum of user rates (C_total), bytes per second (Mbit/s x 125000)",
       Decades(5, 9), [](const ::scfl::v1::EpisodeSummary& e) {
         return e.kpis().throughput_mbps() * kBytesPerMbit;
       }},
      {"jfi_rate", "Episode's mean Jain index of the user rates, 0 to 1", Unit(),
       [](const ::scfl::v1::EpisodeSummary& e) { return e.kpis().jfi_rate(); }},
      {"jfi_load", "Episode's mean Jain index of the per-node loads, 0 to 1", Unit(),
       [](const ::scfl::v1::EpisodeSummary& e) { return e.kpis().jfi_load(); }},
      {"coverage_ratio", "Episode's mean share of users at or above R_min, 0 to 1", Unit(),
       [](const ::scfl::v1::EpisodeSummary& e) { return e.kpis().coverage(); }},
      {"min_qos_bytes_per_second",
       "Episode's mean smallest user rate, bytes per second (Mbit/s x 125000)", Decades(3, 8),
       [](const ::scfl::v1::EpisodeSummary& e) {
         return e.kpis().min_qos_mbps() * kBytesPerMbit;
       }},
      {"reward", "Episode's total reward, sum over steps and UAVs of w.r_i",
       {-1e4, -1e3, -500, -250, -100, -50, 0, 50, 100, 250, 500, 1e3, 2.5e3, 5e3, 1e4},
       [](const ::scfl::v1::EpisodeSummary& e) { return e.total_reward(); }},
      {"energy_joules", "Episode's UAV energy (propulsion + transmit), joules", Decades(2, 7),
       [](const ::scfl::v1::EpisodeSummary& e) { return e.energy_j(); }},
      {"violations", "Episode's C1/C2 clips plus C3 cancellations",
       {0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000},
       [](const ::scfl::v1::EpisodeSummary& e) { return static_cast<double>(e.violations()); }},
  };
  return kpis;
}

// "EnvService" -> "scfl.v1.EnvService" (the gRPC full name, as health checking answers it).
std::string FullServiceName(std::string_view service) {
  if (service.find('.') != std::string_view::npos) return std::string(service);
  return "scfl.v1." + std::string(service);
}

}  // namespace

struct Metrics::Families {
  explicit Families(prometheus::Registry& r)
      : build_info(G(r, "scfl_build_info",
                     "1, labelled with the version and git commit of this process's binary")),
        episodes(C(r, "scfl_episodes_total", "Episodes finished")),
        episode_index(G(r, "scfl_last_episode_index",
                        "0-based chain index of the last finished episode of the phase")),
        steps_per_second(G(r, "scfl_run_steps_per_second",
                           "Env steps per second of wall time over the last finished episode")),
        learner_dropouts(C(r, "scfl_learner_dropouts_total",
                           "Times a learner dropped out of the run (its call failed or missed its "
                           "deadline; it is absent until it rejoins)")),
        learner_rejoins(C(r, "scfl_learner_rejoins_total",
                          "Times a learner that had dropped out rejoined the run")),
        learners_present(G(r, "scfl_learners_present",
                           "Learners taking part in the run's current interval")),
        learners_quorum(G(r, "scfl_learners_quorum",
                          "The run's federation.quorum: the fewest learners it goes on with")),
        rounds(C(r, "scfl_federation_rounds_total", "Federated rounds applied by the GBS")),
        conflicting_pairs(C(r, "scfl_stage1_conflicting_pairs_total",
                            "Objective-gradient pairs with a negative dot product before Stage 1, "
                            "summed over clients and rounds")),
        objective_pairs(C(r, "scfl_stage1_objective_pairs_total",
                          "Objective-gradient pairs examined by Stage 1 (K(K-1)/2 per client "
                          "upload with diagnostics), summed over clients and rounds")),
        stage1_projections(C(r, "scfl_stage1_projections_total",
                             "Stage 1 conflict projections (eq. 18, one per ordered pair "
                             "projected), summed over clients and rounds")),
        projections(C(r, "scfl_stage3_projections_total",
                      "Stage 3 temporal projections (or active anchor constraints) applied")),
        anchor_dot_min(G(r, "scfl_stage3_anchor_dot_min",
                         "Smallest anchor dot product a_j.u of the last round with anchors, "
                         "before or after Stage 3 (label when); < 0 is interference")),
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
        env_steps(C(r, "scfl_env_steps_total", "Env steps taken")),
        env_step_duration(H(r, "scfl_env_step_duration_seconds",
                            "Wall time of one env step (dynamics, network, rewards), seconds")),
        rpc_duration(H(r, "scfl_rpc_duration_seconds",
                       "Server-side latency of a served RPC (one message of a stream), seconds")),
        rpc_errors(C(r, "scfl_rpc_errors_total", "Served RPCs (stream messages) that failed")) {
    for (const EpisodeKpi& kpi : EpisodeKpis()) {
      const std::string name(kpi.name);
      episode_histograms.push_back(&H(r, ("scfl_episode_" + name).c_str(), kpi.help));
      episode_gauges.push_back(&G(r, ("scfl_last_episode_" + name).c_str(),
                                  (std::string("Last finished ") + kpi.help).c_str()));
    }
  }

  Family<Gauge>& build_info;
  std::vector<Family<Histogram>*> episode_histograms;  // in EpisodeKpis() order
  std::vector<Family<Gauge>*> episode_gauges;          // idem
  Family<Counter>& episodes;
  Family<Gauge>& episode_index;
  Family<Gauge>& steps_per_second;
  Family<Counter>& learner_dropouts;
  Family<Counter>& learner_rejoins;
  Family<Gauge>& learners_present;
  Family<Gauge>& learners_quorum;
  Family<Counter>& rounds;
  Family<Counter>& conflicting_pairs;
  Family<Counter>& objective_pairs;
  Family<Counter>& stage1_projections;
  Family<Counter>& projections;
  Family<Gauge>& anchor_dot_min;
  Family<Gauge>& cosine_weight;
  Family<Gauge>& client_grad_norm;
  Family<Gauge>& aggregate_grad_norm;
  Family<Gauge>& policy_entropy;
  Family<Gauge>& critic_value_loss;
  Family<Gauge>& critic_explained_variance;
  Family<Gauge>& anchor_memory;
  Family<Gauge>& ewc_tasks;
  Family<Counter>& task_ends;
  // Created at the first record (an unrecorded family is not exported): only the env process
  // exports env steps.
  Family<Counter>& env_steps;
  Family<Histogram>& env_step_duration;
  Family<Histogram>& rpc_duration;
  Family<Counter>& rpc_errors;

  absl::Mutex mu;
  std::string run ABSL_GUARDED_BY(mu);
  Counter* env_steps_total ABSL_GUARDED_BY(mu) = nullptr;
  Histogram* env_step_seconds ABSL_GUARDED_BY(mu) = nullptr;
  // Family::Add constructs a metric (for a histogram: its buckets) on every call before looking
  // the labels up, so the per-call RPC histograms are cached here, keyed "service\0rpc".
  std::map<std::string, Histogram*, std::less<>> rpc_histograms ABSL_GUARDED_BY(mu);
};

Metrics::Metrics()
    : registry_(std::make_shared<prometheus::Registry>()),
      families_(std::make_unique<Families>(*registry_)) {
  families_->build_info
      .Add({{"version", std::string(Version())}, {"commit", std::string(GitCommit())}})
      .Set(1);
}

// Out of line: Families is incomplete in the header.
Metrics::~Metrics() = default;

void Metrics::SetRun(std::string_view run) {
  while (run.size() > 1 && run.back() == '/') run.remove_suffix(1);
  if (const size_t slash = run.rfind('/'); slash != std::string_view::npos && run.size() > 1) {
    run.remove_prefix(slash + 1);
  }
  absl::MutexLock lock(&families_->mu);
  families_->run = std::string(run);
}

void Metrics::RecordEpisode(const ::scfl::v1::EpisodeSummary& e, double steps_per_second) {
  Families& f = *families_;
  std::string run;
  {
    absl::MutexLock lock(&f.mu);
    run = f.run;
  }
  const prometheus::Labels l = {{"method", e.method()},
                                {"phase", e.phase()},
                                {"run", run},
                                {"seed", absl::StrCat(e.seed())}};
  const std::vector<EpisodeKpi>& kpis = EpisodeKpis();
  for (size_t k = 0; k < kpis.size(); ++k) {
    const double v = kpis[k].value(e);
    f.episode_histograms[k]->Add(l, kpis[k].buckets).Observe(v);
    f.episode_gauges[k]->Add(l).Set(v);
  }
  f.episode_index.Add(l).Set(e.episode());
  f.episodes.Add(l).Increment();
  f.steps_per_second.Add({{"method", e.method()}, {"run", run}}).Set(steps_per_second);
}

void Metrics::StartLearners(std::string_view method, int num_learners, int quorum) {
  Families& f = *families_;
  std::string run;
  {
    absl::MutexLock lock(&f.mu);
    run = f.run;
  }
  const std::string m(method);
  for (int i = 0; i < num_learners; ++i) {
    const prometheus::Labels lu = {{"method", m}, {"run", run}, {"uav", absl::StrCat(i)}};
    f.learner_dropouts.Add(lu);
    f.learner_rejoins.Add(lu);
  }
  f.learners_present.Add({{"method", m}, {"run", run}}).Set(num_learners);
  f.learners_quorum.Add({{"method", m}, {"run", run}}).Set(quorum);
}

void Metrics::RecordMembership(std::string_view method, int uav, bool joined, int present) {
  Families& f = *families_;
  std::string run;
  {
    absl::MutexLock lock(&f.mu);
    run = f.run;
  }
  const std::string m(method);
  const prometheus::Labels lu = {{"method", m}, {"run", run}, {"uav", absl::StrCat(uav)}};
  (joined ? f.learner_rejoins : f.learner_dropouts).Add(lu).Increment();
  f.learners_present.Add({{"method", m}, {"run", run}}).Set(present);
}

void Metrics::RecordRound(std::string_view method, const ::scfl::v1::RoundSummary& round) {
  const prometheus::Labels l = {{"method", std::string(method)}};
  Families& f = *families_;
  f.rounds.Add(l).Increment();
  f.conflicting_pairs.Add(l).Increment(
      std::accumulate(round.conflicting_pairs().begin(), round.conflicting_pairs().end(), 0.0));
  f.stage1_projections.Add(l).Increment(
      std::accumulate(round.conflicts_resolved().begin(), round.conflicts_resolved().end(), 0.0));
  double pairs = 0;  // K(K-1)/2 per client that sent its diagnostics
  for (const auto& norms : round.objective_grad_norms()) {
    const double k = norms.values_size();
    pairs += k * (k - 1) / 2;
  }
  f.objective_pairs.Add(l).Increment(pairs);
  f.projections.Add(l).Increment(round.num_projections());
  if (round.anchor_dot_before_size() > 0) {
    f.anchor_dot_min.Add({{"method", std::string(method)}, {"when", "before"}})
        .Set(*std::min_element(round.anchor_dot_before().begin(), round.anchor_dot_before().end()));
  }
  if (round.anchor_dot_after_size() > 0) {
    f.anchor_dot_min.Add({{"method", std::string(method)}, {"when", "after"}})
        .Set(*std::min_element(round.anchor_dot_after().begin(), round.anchor_dot_after().end()));
  }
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
  Families& f = *families_;
  Counter* steps = nullptr;
  Histogram* duration = nullptr;
  {
    absl::MutexLock lock(&f.mu);
    if (f.env_steps_total == nullptr) {
      f.env_steps_total = &f.env_steps.Add({});
      f.env_step_seconds = &f.env_step_duration.Add({}, EnvStepBuckets());
    }
    steps = f.env_steps_total;
    duration = f.env_step_seconds;
  }
  steps->Increment();
  duration->Observe(seconds);
}

void Metrics::RecordRpc(std::string_view service, std::string_view rpc, double seconds,
                        absl::StatusCode code) {
  Families& f = *families_;
  std::string key = std::string(service) + '\0' + std::string(rpc);
  Histogram* h = nullptr;
  {
    absl::MutexLock lock(&f.mu);
    auto it = f.rpc_histograms.find(key);
    if (it == f.rpc_histograms.end()) {
      h = &f.rpc_duration.Add({{"service", FullServiceName(service)}, {"rpc", std::string(rpc)}},
                              RpcBuckets());
      f.rpc_histograms.emplace(std::move(key), h);
    } else {
      h = it->second;
    }
  }
  h->Observe(seconds);
  if (code != absl::StatusCode::kOk) {
    f.rpc_errors
        .Add({{"service", FullServiceName(service)},
              {"rpc", std::string(rpc)},
              {"code", absl::StatusCodeToString(code)}})
        .Increment();
  }
  UpdateHealth(service, code);
}

static bool IsServerFault(absl::StatusCode code) {
  return code == absl::StatusCode::kInternal || code == absl::StatusCode::kResourceExhausted ||
         code == absl::StatusCode::kDataLoss || code == absl::StatusCode::kUnknown;
}

void Metrics::UpdateHealth(std::string_view service, absl::StatusCode code) {
  const bool fault = IsServerFault(code);
  if (!fault && code != absl::StatusCode::kOk) return;
  const std::string name = FullServiceName(service);
  absl::MutexLock lock(&health_mu_);
  bool& faulted = faulted_[name];
  if (faulted == fault) return;
  faulted = fault;
  for (const auto& [id, sink] : health_sinks_) sink(name, !fault);
}

int Metrics::AddHealthSink(HealthSink sink) {
  absl::MutexLock lock(&health_mu_);
  const int id = next_sink_++;
  health_sinks_.emplace(id, std::move(sink));
  return id;
}

void Metrics::RemoveHealthSink(int id) {
  absl::MutexLock lock(&health_mu_);
  health_sinks_.erase(id);
}

bool Metrics::Serving(std::string_view service) const {
  absl::MutexLock lock(&health_mu_);
  auto it = faulted_.find(FullServiceName(service));
  return it == faulted_.end() || !it->second;
}

std::string Metrics::Serialize() const {
  return prometheus::TextSerializer().Serialize(registry_->Collect());
}

}  // namespace scfl::services
