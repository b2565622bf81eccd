// Stage 2 of SCFL: spatial federated cosine aggregation at the GBS (paper Section IV-C, eqs.
// 19-21). Clients whose gradient points away from the consensus g_avg are down-weighted, but never
// below the floor delta, so a divergent (non-IID) client is attenuated rather than dropped.
#ifndef SCFL_CORE_ALIGN_COSINE_AGGREGATION_H_
#define SCFL_CORE_ALIGN_COSINE_AGGREGATION_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/align/client_update.h"

namespace scfl::align {

struct CosineAggregationOptions {
  Scalar delta = 0.01;  // the floor of omega_i (eq. 20); REQUIRES 0 < delta <= 1
};

// Returns the Stage 2 aggregate of one round:
//   g_avg = 1/N sum_i g_i                                   (eq. 19)
//   omega_i = max(delta, cos(g_i, g_avg))                   (eq. 20)
//   g_agg = sum_i tilde_omega_i g_i, tilde_omega_i = omega_i / sum_j omega_j   (eq. 21)
// with Aggregate::weights = tilde_omega and Aggregate::cosines = cos(g_i, g_avg).
// Every sum runs over the clients in ascending client_id order, so the result is bit-identical for
// any order of arrival.
// Degenerate cases: the cosine of a zero vector is defined as 0, so a client with g_i = 0 gets the
// floor omega_i = delta (it adds nothing to g_agg but keeps its share of the normalisation), and
// when g_avg = 0 (all clients zero or exactly cancelling) every omega_i = delta: equal weights,
// g_agg = g_avg. Errors: InvalidArgument for bad uploads (see SortedClientOrder) or delta outside
// (0, 1].
absl::StatusOr<Aggregate> CosineAggregate(const std::vector<ClientUpdate>& clients,
                                          const CosineAggregationOptions& options = {});

// Returns cos(x, y) = x . y / (|x| |y|), clamped to [-1, 1], and 0 when either vector is zero.
// REQUIRES: x.size() == y.size().
Scalar Cosine(const Vector& x, const Vector& y);

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_COSINE_AGGREGATION_H_
