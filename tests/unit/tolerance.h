// Tolerances of the numeric tests for the networks' scalar type (core/nn/types.h). The networks are
// float32 by default and double in the `double` build (-DSCFL_SCALAR=double; `make test` builds it
// and runs its numeric tests too), so a test states the tolerance it holds to in each: the double
// one is the tight check of the mathematics (finite differences to ~1e-8, identities to ~1e-12),
// the float32 one says what the product's precision gives (machine epsilon 6e-8 instead of 1e-16).
#ifndef SCFL_TESTS_UNIT_TOLERANCE_H_
#define SCFL_TESTS_UNIT_TOLERANCE_H_

#include <type_traits>

#include "core/nn/types.h"

namespace scfl::testing {

// True in the default build (float32 networks), false in the double build.
inline constexpr bool kFloat32 = std::is_same_v<nn::Scalar, float>;

// Returns `in_double` when the networks are double, `in_float32` when they are float32.
constexpr double Tol(double in_double, double in_float32) { return kFloat32 ? in_float32 : in_double; }

// The central-difference step: the error is O(h^2 f''') + O(eps |f| / h), smallest near
// h = eps^(1/3): h = 1e-5 in double (~1e-10 + 1e-11), 3e-3 in float32 (~1e-5 + 2e-5).
inline constexpr double kFdStep = kFloat32 ? 3e-3 : 1e-5;

}  // namespace scfl::testing

#endif  // SCFL_TESTS_UNIT_TOLERANCE_H_
