#include "core/align/client_update.h"

#include <algorithm>
#include <numeric>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"
#include "core/nn/fast_math.h"

namespace scfl::align {

absl::StatusOr<std::vector<int>> SortedClientOrder(const std::vector<ClientUpdate>& clients,
                                                   bool require_positive_samples) {
  if (clients.empty()) return absl::InvalidArgumentError("aggregation: no client updates");
  const Eigen::Index p = clients.front().g.size();
  for (const ClientUpdate& c : clients) {
    if (c.g.size() == 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("aggregation: client %d sent an empty gradient", c.client_id));
    }
    if (c.g.size() != p) {
      return absl::InvalidArgumentError(
          absl::StrFormat("aggregation: client %d gradient has %d entries, expected %d",
                          c.client_id, c.g.size(), p));
    }
    if (!nn::AllFinite(c.g)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("aggregation: client %d gradient has a NaN or Inf entry", c.client_id));
    }
    if (require_positive_samples && c.num_samples <= 0) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "aggregation: client %d num_samples = %d, must be > 0", c.client_id, c.num_samples));
    }
  }
  return OrderByClientId(clients);
}

absl::StatusOr<std::vector<int>> OrderByClientId(const std::vector<ClientUpdate>& clients) {
  std::vector<int> order(clients.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return clients[a].client_id < clients[b].client_id; });
  for (size_t n = 1; n < order.size(); ++n) {
    if (clients[order[n]].client_id == clients[order[n - 1]].client_id) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "aggregation: client id %d appears more than once", clients[order[n]].client_id));
    }
  }
  return order;
}

}  // namespace scfl::align
