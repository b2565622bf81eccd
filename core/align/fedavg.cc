#include "core/align/fedavg.h"

namespace scfl::align {

absl::StatusOr<Aggregate> FedAvg(const std::vector<ClientUpdate>& clients,
                                 const FedAvgOptions& options) {
  absl::StatusOr<std::vector<int>> order = SortedClientOrder(clients, options.weight_by_samples);
  if (!order.ok()) return order.status();
  const int n = static_cast<int>(order->size());

  Aggregate out;
  out.client_ids.reserve(n);
  out.weights.reserve(n);
  Scalar total = 0.0;
  for (int idx : *order) {
    const Scalar w =
        options.weight_by_samples ? static_cast<Scalar>(clients[idx].num_samples) : 1.0;
    out.client_ids.push_back(clients[idx].client_id);
    out.weights.push_back(w);
    total += w;
  }
  out.g_agg = Vector::Zero(clients.front().g.size());
  for (int r = 0; r < n; ++r) {
    out.weights[r] /= total;
    out.g_agg += out.weights[r] * clients[(*order)[r]].g;
  }
  return out;
}

}  // namespace scfl::align
