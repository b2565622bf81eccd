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

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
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

  // The text exposition of the registry (what /metrics returns), for tests and `scfl run`.
  std::string Serialize() const;

 private:
  struct Families;
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<Families> families_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_METRICS_H_
