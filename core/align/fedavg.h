// FedAvg (McMahan et al., 2017): the plain mean of the clients' gradients, optionally weighted by
// their sample counts. Used by the baselines (Fed-MAPPO, Fed-MAPPO w/ EWC) and by the SCFL ablation
// "without spatial aggregation" in place of Stage 2.
#ifndef SCFL_CORE_ALIGN_FEDAVG_H_
#define SCFL_CORE_ALIGN_FEDAVG_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/align/client_update.h"

namespace scfl::align {

struct FedAvgOptions {
  bool weight_by_samples = false;  // weights n_i / sum_j n_j instead of 1/N
};

// Returns g_agg = sum_i w_i g_i with w_i = 1/N, or n_i / sum_j n_j when weight_by_samples, summed
// in ascending client_id order (bit-identical for any order of arrival); Aggregate::cosines is
// empty. Errors: InvalidArgument for bad uploads (see SortedClientOrder; num_samples must be > 0
// when weight_by_samples).
absl::StatusOr<Aggregate> FedAvg(const std::vector<ClientUpdate>& clients,
                                 const FedAvgOptions& options = {});

}  // namespace scfl::align

#endif  // SCFL_CORE_ALIGN_FEDAVG_H_
