// Central finite differences for the learning-stack gradient tests.
#ifndef SCFL_TESTS_UNIT_NN_GRADIENT_CHECK_H_
#define SCFL_TESTS_UNIT_NN_GRADIENT_CHECK_H_

#include <algorithm>
#include <functional>

#include "core/nn/types.h"
#include "tests/unit/tolerance.h"

namespace scfl::nn::testing {

// The per-scalar tolerances (tests/unit/tolerance.h), reachable as testing::Tol in scfl::nn.
using scfl::testing::kFdStep;
using scfl::testing::kFloat32;
using scfl::testing::Tol;

// Returns the central-difference gradient of f at x with step h (default scfl::testing::kFdStep: in
// double, truncation O(h^2 f''') ~ 1e-10 and rounding O(eps |f| / h) ~ 1e-11 for h = 1e-5 and
// |f| ~ 1; in float32, h = 3e-3 gives ~1e-5 + 2e-5 |f|).
inline Vector FiniteDifference(const std::function<Scalar(const Vector&)>& f, const Vector& x,
                               Scalar h = static_cast<Scalar>(scfl::testing::kFdStep)) {
  Vector g(x.size());
  Vector xp = x;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    xp(i) = x(i) + h;
    const Scalar fp = f(xp);
    xp(i) = x(i) - h;
    const Scalar fm = f(xp);
    xp(i) = x(i);
    g(i) = (fp - fm) / (2 * h);
  }
  return g;
}

// Returns ||a - b|| / max(||a||, ||b||, floor): the norm-wise relative error of two gradients.
inline Scalar RelativeError(const Vector& a, const Vector& b, Scalar floor = 1e-12) {
  return (a - b).norm() / std::max({a.norm(), b.norm(), floor});
}

// Returns max_i |a_i - b_i| / max(|a_i|, |b_i|, floor): the worst element-wise relative error.
inline Scalar MaxElementError(const Vector& a, const Vector& b, Scalar floor = 1e-6) {
  Scalar worst = 0;
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    worst = std::max(worst, std::abs(a(i) - b(i)) / std::max({std::abs(a(i)), std::abs(b(i)), floor}));
  }
  return worst;
}

inline Vector Flatten(const Matrix& m) { return Eigen::Map<const Vector>(m.data(), m.size()); }

inline Matrix Unflatten(const Vector& v, Eigen::Index rows, Eigen::Index cols) {
  return Eigen::Map<const Matrix>(v.data(), rows, cols);
}

}  // namespace scfl::nn::testing

#endif  // SCFL_TESTS_UNIT_NN_GRADIENT_CHECK_H_
