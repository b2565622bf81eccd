#include "core/nn/fast_math.h"

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

namespace scfl::nn {

#if defined(__SSE__)
// MXCSR bit 15 = flush to zero (FTZ), bit 6 = denormals are zero (DAZ).
constexpr unsigned int kFtzDaz = 0x8040;
ScopedFlushSubnormals::ScopedFlushSubnormals() : saved_(_mm_getcsr()) {
  _mm_setcsr(saved_ | kFtzDaz);
}
ScopedFlushSubnormals::~ScopedFlushSubnormals() { _mm_setcsr(saved_); }
#else
ScopedFlushSubnormals::ScopedFlushSubnormals() = default;
ScopedFlushSubnormals::~ScopedFlushSubnormals() = default;
#endif

namespace {

// The double-precision kernel (Scalar = double).
void TanhKernel(Eigen::MatrixXd* z) {
  // Cephes tanh.c coefficients (Moshier), relative error ~2e-16 on |x| < 0.625.
  constexpr Scalar kP0 = -9.64399179425052238628e-1;
  constexpr Scalar kP1 = -9.92877231001918586564e1;
  constexpr Scalar kP2 = -1.61468768441708447952e3;
  constexpr Scalar kQ0 = 1.12811678491632931402e2;
  constexpr Scalar kQ1 = 2.23548839060100448583e3;
  constexpr Scalar kQ2 = 4.84406305325125486048e3;
  // Branch-free so every step vectorises (Eigen 3.4's select() is scalar): both branches are written
  // as num / den, blended with a 0/1 mask m, and divided once.
  //   |x| >= 0.625: (e - 1) / (e + 1), e = exp(2 x_c), x_c = clamp(x, -22, 22) (tanh(22) rounds to
  //                 1, and exp never overflows; e - 1 has no cancellation since e <= exp(-1.25)
  //                 or e >= exp(1.25));
  //   |x| <  0.625: x_s (Q + x_s^2 P) / Q with x_s = clamp(x, -1, 1) = x there (the clamp keeps the
  //                 unused branch finite, so 0 * branch never makes a NaN for infinite x).
  // Eigen's max/min follow std::max/std::min (a NaN first operand is returned), so NaN stays NaN
  // (FastMathTest.TanhEdgeCases holds this).
  using Scalar = double;
  Eigen::ArrayXd xc(z->rows()), xs(z->rows()), m(z->rows()), q(z->rows()), e(z->rows());
  for (Eigen::Index j = 0; j < z->cols(); ++j) {
    auto x = z->col(j).array();
    xc = x.max(-22.0).min(22.0);
    xs = x.max(-1.0).min(1.0);
    m = (x.abs() >= 0.625).template cast<Scalar>();
    e = (2.0 * xc).exp();
    const auto s = xs.square();
    q = ((s + kQ0) * s + kQ1) * s + kQ2;
    const auto p = (kP0 * s + kP1) * s + kP2;
    x = (m * (e - 1.0) + (1.0 - m) * (xs * (q + s * p))) / (m * (e + 1.0) + (1.0 - m) * q);
  }
}

// Eigen's float tanh is vectorised (a clamped rational approximation, a few ulp, NaN kept).
void TanhKernel(Eigen::MatrixXf* z) { z->array() = z->array().tanh(); }

}  // namespace

void TanhInPlace(Matrix* z) { TanhKernel(z); }

}  // namespace scfl::nn
