// Element-wise math on Eigen arrays that Eigen 3.4 does not vectorise itself, and the packet
// helpers of the env's fused loops.
#ifndef SCFL_CORE_ENV_VECTOR_MATH_H_
#define SCFL_CORE_ENV_VECTOR_MATH_H_

#include <Eigen/Core>

namespace scfl::env {

// Eigen's packet of doubles (4 with AVX2) and its size: the fused loops of the env go over the
// users one packet at a time with Eigen's own packet functions (pexp, plog, pdiv ...), so that a
// user in a full packet gets exactly the bits an Eigen array expression gives it, and the users
// after the last full packet (M mod packet size, Eigen's scalar tail: std::exp, std::log) get the
// scalar code's.
using Packet = Eigen::internal::packet_traits<double>::type;
inline constexpr int kPacketSize = Eigen::internal::packet_traits<double>::size;

// Keeps v as computed, rounded to double: the compiler may not contract the operation that
// produced it with the one that consumes it into an FMA. A fused loop puts one after each value
// the unfused formulation stored into an array (where no contraction could cross), so that both
// round the same.
template <typename T>
inline void Materialise(T& v) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  asm("" : "+x"(v));
#else
  volatile T keep = v;
  v = keep;
#endif
}

// The temporaries of AtanNonNegative, kept by the caller so that repeated calls of one size
// allocate nothing.
struct AtanScratch {
  Eigen::ArrayXd x, xr, y0, bits, z, p, q;
};

// Writes atan(x) for x >= 0 (including +inf), element-wise, vectorisable, into *out. Cephes' atan
// (S. Moshier): range reduction to |x| <= tan(pi/8) and a rational approximation; relative error
// ~1e-16 over the whole range (tests compare with std::atan). No allocation once *scratch and *out
// have x's size.
template <typename Derived>
void AtanNonNegative(const Eigen::ArrayBase<Derived>& x_in, AtanScratch* scratch,
                     Eigen::ArrayXd* out) {
  constexpr double kT3P8 = 2.41421356237309504880;  // tan(3 pi / 8)
  constexpr double kPio2 = 1.57079632679489661923;
  constexpr double kPio4 = 0.78539816339744830962;
  constexpr double kMoreBits = 6.123233995736765886130e-17;
  AtanScratch& s = *scratch;
  s.x = x_in;
  const Eigen::ArrayXd& x = s.x;
  const auto big = (x > kT3P8);
  const auto mid = (x > 0.66) && !(x > kT3P8);
  s.xr = big.select(-1.0 / x, mid.select((x - 1.0) / (x + 1.0), x));
  s.y0 = big.select(Eigen::ArrayXd::Constant(x.size(), kPio2),
                    mid.select(Eigen::ArrayXd::Constant(x.size(), kPio4), 0.0));
  s.bits = big.select(Eigen::ArrayXd::Constant(x.size(), kMoreBits),
                      mid.select(Eigen::ArrayXd::Constant(x.size(), 0.5 * kMoreBits), 0.0));
  const Eigen::ArrayXd& xr = s.xr;
  s.z = xr * xr;
  const Eigen::ArrayXd& z = s.z;
  s.p = ((((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z - 7.500855792314704667340e1) * z -
          1.228866684490136173410e2) * z - 6.485021904942025371773e1);
  s.q = (((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z + 4.328810604912902668951e2) * z +
          4.853903996359136964868e2) * z + 1.945506571482613964425e2);
  *out = s.y0 + (xr + xr * z * s.p / s.q + s.bits);
}

// The same, returning a new array (tests and one-off callers).
template <typename Derived>
Eigen::ArrayXd AtanNonNegative(const Eigen::ArrayBase<Derived>& x_in) {
  AtanScratch scratch;
  Eigen::ArrayXd out;
  AtanNonNegative(x_in, &scratch, &out);
  return out;
}

// Writes log(1 + x) for finite x >= 0 into *out, element-wise and vectorised (Eigen 3.4 vectorises
// log but neither log1p nor select for double): with u = 1 + x as rounded, log1p(x) =
// log(u) x / (u - 1), within a few ulp of the exact value (Goldberg's trick), and x itself where
// u == 1. *one_plus is scratch (u). No allocation once *one_plus and *out have x's size. Tests
// compare with std::log1p.
inline void Log1pNonNegative(const Eigen::ArrayXd& x, Eigen::ArrayXd* one_plus, Eigen::ArrayXd* out) {
  *one_plus = 1.0 + x;
  *out = one_plus->log() * (x / (*one_plus - 1.0));
  for (Eigen::Index i = 0; i < x.size(); ++i)
    if ((*one_plus)[i] == 1.0) (*out)[i] = x[i];
}

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_VECTOR_MATH_H_
