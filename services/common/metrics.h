// Prometheus metrics of the platform (prometheus-cpp; every series is documented in
// docs/metrics.md). One Metrics per process: each service class records into the one it is given
// (embedded mode: all three classes and the driver share one), and Serve() exposes it on
// --metrics-port at /metrics. Thread-safe (prometheus-cpp's metrics are).
//
// A family appears in the exposition only once its process has recorded into it, so each process
// exports only the series it owns (the driver: episodes; the env: steps; the federation: rounds,
// Stage 1/3, critic, anchors; every gRPC server: its RPCs), plus scfl_build_info everywhere.
#ifndef SCFL_SERVICES_COMMON_METRICS_H_
#define SCFL_SERVICES_COMMON_METRICS_H_

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "prometheus/registry.h"
#include "scfl/v1/common.pb.h"

namespace scfl::services {

class Metrics {
 public:
  Metrics();  // a fresh registry with every family registered, and scfl_build_info set
  ~Metrics();
  Metrics(const Metrics&) = delete;
  Metrics& operator=(const Metrics&) = delete;

  std::shared_ptr<prometheus::Registry> registry() const { return registry_; }

  // Driver: the `run` label of the episode families from now on: the last path component of the
  // run folder `run` ("runs/scfl-seed1/" -> "scfl-seed1"); "" until set.
  void SetRun(std::string_view run);
  // Driver: one finished episode. Every episode is one observation of each KPI histogram
  // (scfl_episode_*: _count/_sum/_bucket, so none is lost between two scrapes) and sets the
  // last-episode gauges (scfl_last_episode_*), labelled method, phase, run, seed; an episodes
  // counter; a steps/s gauge (method, run).
  void RecordEpisode(const ::scfl::v1::EpisodeSummary& episode, double steps_per_second);
  // Driver, quorum and rejoin (a G-MAPPO run with learner processes): the run's N learners, all
  // present, and the quorum; every per-UAV counter starts at 0 (a query sees them before the first
  // drop-out). Labels method, run (SetRun first), and uav for the counters.
  void StartLearners(std::string_view method, int num_learners, int quorum);
  // Driver: learner `uav` dropped out (joined = false) or rejoined; `present` learners now.
  void RecordMembership(std::string_view method, int uav, bool joined, int present);
  // Federation: one applied round (round counter; Stage 1 conflict counters from the diagnostics;
  // Stage 3 projection counter and anchor dot products; per-UAV cosine weight gauges;
  // gradient-norm gauges).
  void RecordRound(std::string_view method, const ::scfl::v1::RoundSummary& round);
  // Federation: one critic fit (an interval's ComputeAdvantages): the vector value loss before and
  // after the fit, and the explained variance of each head (K values, in objective order).
  void RecordCriticFit(std::string_view method, double value_loss_before, double value_loss_after,
                       const std::vector<double>& explained_variance);
  // Federation: anchors in memory, EWC tasks, after a task end (and a task-end counter).
  void RecordTaskEnd(std::string_view method, int num_anchors, int ewc_tasks);
  // Env: one step taken and its duration.
  void RecordEnvStep(double seconds);
  // gRPC adapters: one served call's latency and result code. `service` is the proto service
  // ("EnvService" or its full name "scfl.v1.EnvService"; exported as the full name), `rpc` the
  // RPC's name ("Step").
  void RecordRpc(std::string_view service, std::string_view rpc, double seconds,
                 absl::StatusCode code);

  // Health (services/common/server.h). A service that answers a call with a server-side fault
  // (INTERNAL, RESOURCE_EXHAUSTED, DATA_LOSS, UNKNOWN: the service, not the request, failed) cannot
  // serve: RecordRpc then calls every sink with (full service name, false), and with (name, true)
  // at that service's next OK call. Client faults (INVALID_ARGUMENT, FAILED_PRECONDITION, ...)
  // change nothing. A sink is called under a lock (transitions arrive in order; it must not call
  // back into Metrics). AddHealthSink returns an id for RemoveHealthSink, after which the sink is
  // never called again.
  using HealthSink = std::function<void(const std::string& service, bool serving)>;
  int AddHealthSink(HealthSink sink);
  void RemoveHealthSink(int id);
  // Whether `service` (either name form) is serving by the rule above (true until a fault).
  bool Serving(std::string_view service) const;

  // The text exposition of the registry (what /metrics returns), for tests and `scfl run`.
  std::string Serialize() const;

 private:
  struct Families;
  void UpdateHealth(std::string_view service, absl::StatusCode code);
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<Families> families_;
  mutable absl::Mutex health_mu_;
  std::map<int, HealthSink> health_sinks_ ABSL_GUARDED_BY(health_mu_);
  std::map<std::string, bool> faulted_ ABSL_GUARDED_BY(health_mu_);  // full name -> faulted
  int next_sink_ = 0 ABSL_GUARDED_BY(health_mu_);
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_METRICS_H_
