// The input of the server-side aggregation rules (Stage 2 cosine aggregation, FedAvg): one uploaded
// gradient per client, and the aggregate they produce. The rules are pure functions over these
// values and never see the transport (ARCHITECTURE: strategy apart from transport); a client that
// sent no result is simply absent from the list.
#ifndef SCFL_CORE_ALIGN_CLIENT_UPDATE_H_
#define SCFL_CORE_ALIGN_CLIENT_UPDATE_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/nn/types.h"

namespace scfl::align {

using nn::Matrix;
using nn::Scalar;
using nn::Vector;

// One client's upload for a federated round.
struct ClientUpdate {
  int client_id = 0;        // UAV index i; ids are unique within a round
  Vector g;                 // g_i: the client's consolidated flat gradient (Stage 1 output)
  int64_t num_samples = 1;  // transitions behind g_i; used only by sample-weighted FedAvg
};

// What an aggregation rule returns; every per-client field is in ascending client_id order.
struct Aggregate {
  Vector g_agg;                 // the aggregated gradient (eq. 21 for Stage 2)
  std::vector<int> client_ids;  // the clients, sorted by id
  std::vector<Scalar> weights;  // tilde omega_i (sum to 1), in client_ids order
  std::vector<Scalar> cosines;  // cos(g_i, g_avg) (eq. 20, before the floor); empty for FedAvg
};

// Validates a round's uploads and returns the indices of `clients` in ascending client_id order.
// Errors (InvalidArgument, naming the client): an empty list, a duplicate id, an empty gradient, a
// gradient whose size differs from the first one's, a NaN/Inf entry, or (when
// `require_positive_samples`) num_samples <= 0.
absl::StatusOr<std::vector<int>> SortedClientOrder(const std::vector<ClientUpdate>& clients,
                                                   bool require_positive_samples = false);

// SortedClientOrder's ordering alone, for a caller that has validated the gradients already
// (GbsServer::ApplyRound, on every round): the indices in ascending client_id order, or
// InvalidArgument naming a duplicate id.
absl::StatusOr<std::vector<int>> OrderByClientId(const std::vector<ClientUpdate>& clients);

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_CLIENT_UPDATE_H_
