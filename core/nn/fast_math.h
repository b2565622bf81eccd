// Vectorised elementwise functions for the network kernels. Eigen 3.4 has no SIMD tanh for doubles
// (it calls libm per element, ~80% of an actor forward pass), so for Scalar = double tanh is built
// here from Eigen's vectorised exp with the Cephes scheme, accurate to a few ulp over the whole real
// line; for Scalar = float (the default, types.h) Eigen's own vectorised float tanh is used.
#ifndef SCFL_CORE_NN_FAST_MATH_H_
#define SCFL_CORE_NN_FAST_MATH_H_

#include <cmath>

#include "core/nn/types.h"

namespace scfl::nn {

// Returns max_i |x_i| (0 for an empty x), NaN when some x_i is NaN, in one vectorised pass: about
// 6x faster than Eigen's allFinite() or an entry-by-entry loop (2.6 vs 15 us for 22,151 floats).
// The validation of gradients and parameters on the hot path (every round) goes through it.
template <class Derived>
double MaxAbs(const Eigen::DenseBase<Derived>& x) {
  if (x.size() == 0) return 0.0;
  return static_cast<double>(x.derived().array().abs().template maxCoeff<Eigen::PropagateNaN>());
}

// True when every x_i is finite (no NaN, no +-Inf); one vectorised pass (MaxAbs).
template <class Derived>
bool AllFinite(const Eigen::DenseBase<Derived>& x) {
  return std::isfinite(MaxAbs(x));
}

// Replaces every element x of *z by tanh(x): for |x| >= 0.625, sign(x) (e - 1) / (e + 1) with
// e = exp(2 min(|x|, 22)); below, the Cephes rational minimax approximation x + x^3 P(x^2) / Q(x^2). NaN stays NaN,
// +-inf gives +-1. REQUIRES: z != nullptr.
void TanhInPlace(Matrix* z);

// While alive, the calling thread's floating-point unit flushes subnormal results to zero and reads
// subnormal inputs as zero (x86 MXCSR FTZ and DAZ); the destructor restores the previous mode. Every
// operation on a subnormal otherwise takes a microcode assist of ~100 cycles. Scoped to a kernel, so
// no thread's mode depends on who created it (the embedded pool, gRPC's threads) and results are the
// same in every mode. A no-op where the mode cannot be set (not x86 SSE).
class ScopedFlushSubnormals {
 public:
  ScopedFlushSubnormals();
  ~ScopedFlushSubnormals();
  ScopedFlushSubnormals(const ScopedFlushSubnormals&) = delete;
  ScopedFlushSubnormals& operator=(const ScopedFlushSubnormals&) = delete;

 private:
  unsigned int saved_ = 0;
};

}  // namespace scfl::nn

#endif  // SCFL_CORE_NN_FAST_MATH_H_
