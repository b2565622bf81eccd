// Rotary-wing propulsion power (Zeng et al., paper eq. 10, SPEC 4).
#ifndef SCFL_CORE_ENV_ENERGY_H_
#define SCFL_CORE_ENV_ENERGY_H_

namespace scfl::env {

struct PropulsionParams {
  double p0_w = 79.856;       // blade profile power in hover, P0
  double pi_w = 88.628;       // induced power in hover, P_i
  double u_tip_mps = 120.0;   // rotor tip speed U_tip
  double v0_mps = 4.03;       // mean rotor induced velocity in hover v0
  double d0 = 0.6;            // fuselage drag ratio
  double rho = 1.225;         // air density, kg/m^3
  double s = 0.05;            // rotor solidity
  double area_m2 = 0.503;     // rotor disc area A
};

// P_fly(V) in watts for horizontal speed V >= 0 (eq. 10).
// P_fly(0) = 168.484 W, P_fly(10) = 126.029 W, P_fly(20) = 178.296 W with the defaults.
double PropulsionPowerW(double speed_mps, const PropulsionParams& p = {});

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_ENERGY_H_
