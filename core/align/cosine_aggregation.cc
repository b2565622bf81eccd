#include "core/align/cosine_aggregation.h"

#include <algorithm>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace scfl::align {

Scalar Cosine(const Vector& x, const Vector& y) {
  const Scalar nx = x.norm();
  const Scalar ny = y.norm();
  if (nx == 0.0 || ny == 0.0) return 0.0;
  return std::clamp(x.dot(y) / (nx * ny), Scalar{-1}, Scalar{1});
}

absl::StatusOr<Aggregate> CosineAggregate(const std::vector<ClientUpdate>& clients,
                                          const CosineAggregationOptions& options) {
  if (!(options.delta > 0.0 && options.delta <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("cosine aggregation: delta = %g, must be in (0, 1]", options.delta));
  }
  absl::StatusOr<std::vector<int>> order = SortedClientOrder(clients);
  if (!order.ok()) return order.status();
  const int n = static_cast<int>(order->size());
  const Eigen::Index p = clients.front().g.size();

  Vector g_avg = Vector::Zero(p);
  for (int idx : *order) g_avg += clients[idx].g;
  g_avg /= static_cast<Scalar>(n);  // eq. 19

  Aggregate out;
  out.client_ids.reserve(n);
  out.cosines.reserve(n);
  out.weights.reserve(n);
  Scalar omega_sum = 0.0;
  for (int idx : *order) {
    const Scalar cos_i = Cosine(clients[idx].g, g_avg);
    const Scalar omega_i = std::max(options.delta, cos_i);  // eq. 20
    out.client_ids.push_back(clients[idx].client_id);
    out.cosines.push_back(cos_i);
    out.weights.push_back(omega_i);
    omega_sum += omega_i;
  }
  out.g_agg = Vector::Zero(p);
  for (int r = 0; r < n; ++r) {
    out.weights[r] /= omega_sum;                           // eq. 21, tilde omega_i
    out.g_agg += out.weights[r] * clients[(*order)[r]].g;  // eq. 21
  }
  return out;
}

}  // namespace scfl::align
