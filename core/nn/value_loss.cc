#include "core/nn/value_loss.h"

#include "core/nn/check.h"

namespace scfl::nn {

Scalar ValueLoss(const Matrix& v, const Matrix& targets, Matrix* dv) {
  SCFL_NN_CHECK(v.rows() == targets.rows() && v.cols() == targets.cols(), "ValueLoss: shapes");
  SCFL_NN_CHECK(v.cols() > 0, "ValueLoss: empty batch");
  const Scalar inv_batch = 1.0 / static_cast<Scalar>(v.cols());
  if (dv != nullptr) {
    *dv = (v - targets) * inv_batch;
  }
  return 0.5 * (v - targets).squaredNorm() * inv_batch;
}

}  // namespace scfl::nn
