// Server-side alignment costs per federated round (paper Algorithm 1): Stage 2 cosine aggregation
// of N = 4 client gradients followed by Stage 3 projection against two anchors, for the actor's
// parameter count; and Stage 1 conflict resolution for K = 5 objectives on one client.
//
// P: 21767 is the count the task brief gives; an actor 36 -> 128 -> 128 -> 7 has 22151
// (21767 is the count for a 33-dimensional observation), so both are measured.
#include <vector>

#include <benchmark/benchmark.h>

#include "core/align/cosine_aggregation.h"
#include "core/align/gdpo.h"
#include "core/align/temporal_projection.h"
#include "core/common/random.h"

namespace scfl::align {
namespace {

constexpr int kClients = 4;
constexpr int kObjectives = 5;

Vector Gaussian(Rng& rng, Eigen::Index p) {
  Vector v(p);
  for (Eigen::Index i = 0; i < p; ++i) v(i) = rng.Normal();
  return v;
}

// Clients that share a direction opposed to both anchors, so Stage 3 really projects every round.
struct ServerRoundInput {
  std::vector<ClientUpdate> clients;
  AnchorMemory memory;
};

ServerRoundInput MakeServerRound(Eigen::Index p) {
  Rng rng = Rng::Stream(1, "align_bench");
  ServerRoundInput in;
  const Vector shared = Gaussian(rng, p);
  for (int i = 0; i < kClients; ++i) {
    in.clients.push_back({.client_id = i, .g = shared + Gaussian(rng, p)});
  }
  for (const char* task : {"urban", "suburban"}) {
    (void)in.memory.Add(task, -0.5 * shared + Gaussian(rng, p));
  }
  return in;
}

void ServerRound(benchmark::State& state, ProjectionMode mode) {
  const ServerRoundInput in = MakeServerRound(state.range(0));
  int projections = 0;
  for (auto _ : state) {
    absl::StatusOr<Aggregate> agg = CosineAggregate(in.clients);
    absl::StatusOr<ProjectionSummary> proj = ProjectUpdate(in.memory, agg->g_agg, {.mode = mode});
    projections = proj->num_projections;
    benchmark::DoNotOptimize(proj->u.data());
  }
  state.counters["projections"] = projections;
}

void BM_ServerRoundSequential(benchmark::State& state) {
  ServerRound(state, ProjectionMode::kSequential);
}
void BM_ServerRoundExact(benchmark::State& state) { ServerRound(state, ProjectionMode::kExact); }
BENCHMARK(BM_ServerRoundSequential)->Arg(21767)->Arg(22151)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_ServerRoundExact)->Arg(21767)->Arg(22151)->Unit(benchmark::kMicrosecond);

void BM_ResolveConflicts(benchmark::State& state) {
  const Eigen::Index p = state.range(0);
  Rng rng = Rng::Stream(2, "align_bench");
  const Vector d = Gaussian(rng, p);
  Matrix g(p, kObjectives);
  const Scalar c[kObjectives] = {3.0, -2.0, 1.5, -1.0, 2.5};  // 6 of the 10 pairs conflict
  for (int k = 0; k < kObjectives; ++k) g.col(k) = Gaussian(rng, p) + c[k] * d;
  int projections = 0;
  for (auto _ : state) {
    absl::StatusOr<ConflictSummary> s = ResolveConflicts(g, rng);
    projections = s->num_projections;
    benchmark::DoNotOptimize(s->g.data());
  }
  state.counters["projections"] = projections;
}
BENCHMARK(BM_ResolveConflicts)->Arg(21767)->Arg(22151)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace scfl::align
