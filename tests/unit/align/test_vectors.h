// Seeded random vectors and bit-level comparisons shared by the align tests.
#ifndef SCFL_TESTS_UNIT_ALIGN_TEST_VECTORS_H_
#define SCFL_TESTS_UNIT_ALIGN_TEST_VECTORS_H_

#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "core/common/random.h"
#include "core/nn/types.h"
#include "tests/unit/tolerance.h"

// Equal to 4 ulps of nn::Scalar: EXPECT_DOUBLE_EQ in the double build, EXPECT_FLOAT_EQ with
// float32 networks (where 1 / 3 itself is only 1 / 3 to 1e-8).
#define EXPECT_SCALAR_EQ(a, b)                                    \
  do {                                                            \
    if constexpr (scfl::testing::kFloat32) EXPECT_FLOAT_EQ(a, b); \
    else EXPECT_DOUBLE_EQ(a, b);                                  \
  } while (false)

namespace scfl::align::testing {

// Returns a P x K matrix of independent N(0, 1) draws (K = 1: a vector).
inline nn::Matrix RandomMatrix(Rng& rng, Eigen::Index p, Eigen::Index k) {
  nn::Matrix m(p, k);
  for (Eigen::Index c = 0; c < k; ++c) {
    for (Eigen::Index r = 0; r < p; ++r) m(r, c) = rng.Normal();
  }
  return m;
}

inline nn::Vector RandomVector(Rng& rng, Eigen::Index p) { return RandomMatrix(rng, p, 1); }

inline nn::Vector Vec2(nn::Scalar x, nn::Scalar y) { return (nn::Vector(2) << x, y).finished(); }

// float32 tolerances: the rounding of a float dot product of P terms relative to |a| |b|,
// sqrt(P) eps with eps = 6e-8 (the terms' roundings add up like a random walk; P eps is the
// never-reached worst case). A projection is a dot product, a division and an axpy, so the
// residual a . u' it leaves carries this.
inline double DotRounding(Eigen::Index p) { return std::sqrt(static_cast<double>(p)) * 6e-8; }

// True when both have the same shape and the same bits in every entry.
template <typename A, typename B>
bool BitEqual(const A& a, const B& b) {
  static_assert(sizeof(typename A::Scalar) == sizeof(typename B::Scalar));
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(typename A::Scalar) * a.size()) == 0;
}

}  // namespace scfl::align::testing

#endif  // SCFL_TESTS_UNIT_ALIGN_TEST_VECTORS_H_
