// The vector value loss of the multi-head critic V_phi (an Mlp with K outputs, one per reward
// component; SPEC section 8): L = 0.5 * mean_b sum_k (v_kb - target_kb)^2.
#ifndef SCFL_CORE_NN_VALUE_LOSS_H_
#define SCFL_CORE_NN_VALUE_LOSS_H_

#include "core/nn/types.h"

namespace scfl::nn {

// Returns 0.5 * mean over the batch (columns) of sum_k (v(k, b) - targets(k, b))^2 and, when
// dv != nullptr, writes dL/dv = (v - targets) / batch into *dv.
// REQUIRES: v and targets have the same shape, v.cols() > 0.
Scalar ValueLoss(const Matrix& v, const Matrix& targets, Matrix* dv);

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_VALUE_LOSS_H_
