// Vectorised elementwise functions for the network kernels. Eigen 3.4 has no SIMD tanh for doubles
// (it calls libm per element, ~80% of an actor forward pass), so for Scalar = double tanh is built
// here from Eigen's vectorised exp with the Cephes scheme, accurate to a few ulp over the whole real
// line; for Scalar = float (the default, types.h) Eigen's own vectorised float tanh is used.
#ifndef SCFL_CORE_NN_FAST_MATH_H_
#define SCFL_CORE_NN_FAST_MATH_H_

#include "core/nn/types.h"

namespace scfl::nn {

// Replaces every element x of *z by tanh(x): for |x| >= 0.625, sign(x) (e - 1) / (e + 1) with
// e = exp(2 min(|x|, 22)); below, the Cephes rational minimax approximation x + x^3 P(x^2) / Q(x^2). NaN stays NaN,
// +-inf gives +-1. REQUIRES: z != nullptr.
void TanhInPlace(Matrix* z);

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_FAST_MATH_H_
