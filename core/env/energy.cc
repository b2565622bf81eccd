#include "core/env/energy.h"

#include <cmath>

namespace scfl::env {

double PropulsionPowerW(double v, const PropulsionParams& p) {
  const double v2 = v * v;
  const double v04 = p.v0_mps * p.v0_mps * p.v0_mps * p.v0_mps;
  const double blade = p.p0_w * (1.0 + 3.0 * v2 / (p.u_tip_mps * p.u_tip_mps));
  const double parasite = 0.5 * p.d0 * p.rho * p.s * p.area_m2 * v2 * v;
  const double induced =
      p.pi_w * std::sqrt(std::sqrt(1.0 + v2 * v2 / (4.0 * v04)) - v2 / (2.0 * p.v0_mps * p.v0_mps));
  return blade + parasite + induced;  // eq. 10
}

}  // namespace scfl::env
