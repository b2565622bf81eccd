// Ground users: the three spatial distributions of one phase (paper Section III-C, eqs. 6-8) and
// the hybrid RPGM + Gauss-Markov mobility within a phase (Section III-D, eq. 9); SPEC 5.
//
// Spatial models (M = num_users is fixed per phase, so each "process" is conditioned on M):
//  - Urban, Thomas cluster process (eq. 6). C parent points (hotspots) p_c uniform over D shrunk
//    by a margin of 2 sigma_pop on every side. Each user picks a hotspot uniformly (equal weights
//    1/C, i.e. a multinomial split of M instead of Poisson daughter counts) and is placed at
//    p_c + N(0, sigma_pop^2 I); a draw outside D is redrawn (a Gaussian truncated to D).
//  - Suburban, GMM + uniform background (eq. 7). Each user is background with probability alpha
//    (uniform over D, cluster -1), else it picks one of the C' clusters uniformly (pi_c = 1/C')
//    and is placed at mu_c + N(0, sigma^2 I), redrawn while outside D. Centres mu_c are uniform
//    over D shrunk by a margin of sigma.
//  - Rural, homogeneous Poisson (eq. 8): M users uniform over D, cluster -1, no reference points.
//  A margin larger than a quarter of a side of D is cut to that quarter, so the box of centres
//  always keeps at least half of each side (only matters for tiny areas).
//
// Mobility (eq. 9), one Step(dt):
//  1. Reference points (the hotspots / cluster centres) move with a constant-speed velocity
//     vbar_c = reference_speed (cos theta_c, sin theta_c), theta_c ~ U[0, 2 pi) drawn at Reset:
//     p_c <- p_c + vbar_c dt, reflecting off the border of the same shrunk box they were drawn in
//     (mirror the coordinate, negate that component of vbar_c), so urban hotspots stay 2 sigma_pop
//     inside D and suburban centres sigma inside.
//  2. Every user u of cluster c (vbar = 0 for background users, cluster -1):
//       v_u <- alpha_m v_u + (1 - alpha_m) vbar_c(t) + sqrt(1 - alpha_m^2) z,
//              z ~ N(0, sigma_z^2 I)
//       q_u <- q_u + v_u dt
//     then reflection at the border of D: the position is mirrored into D and the velocity
//     component normal to that border negated (a step longer than D folds as many times as
//     needed). Users are therefore always inside D. The memory alpha_m applies per step,
//     whatever dt is.
//  Initial velocities are drawn from the stationary law of eq. 9 for a constant vbar_c:
//  v_u(0) = vbar_c + N(0, sigma_z^2 I), so the velocity statistics do not drift during a phase.
//  Note: eq. 9 ties a user's mean velocity to its group, not its position, so a cluster's spread
//  grows like a random walk (per-axis variance about sigma_z^2 (1 + alpha_m) / (1 - alpha_m) dt^2
//  per step: ~42 m after 200 steps with the SPEC values) while its centroid follows p_c.
//
// Randomness: every draw comes from the caller's scfl::Rng in a fixed order, so one seed gives one
// population and one trajectory. Reset draws, in order: for each reference point its x, y, then
// theta; then for each user its cluster choice, its position (x, y, repeated on redraw) and its
// initial velocity noise (x, y). Step draws z_x, z_y for each user in index order; reference
// points move deterministically.
//
// Thread-safety: none; one population belongs to one env.
#ifndef SCFL_CORE_ENV_USERS_H_
#define SCFL_CORE_ENV_USERS_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "core/common/random.h"

namespace scfl::env {

// The service area D, metres.
struct Area {
  double x_min = 0, x_max = 2000, y_min = 0, y_max = 2000;
};

// Urban = Thomas cluster (eq. 6), suburban = GMM + uniform (eq. 7), rural = homogeneous Poisson
// (eq. 8).
enum class UserLayout { kUrban, kSuburban, kRural };

struct UserProcessOptions {
  UserLayout layout = UserLayout::kRural;
  int num_users = 100;               // M (fixed per phase)
  int num_hotspots = 4;              // urban C
  double sigma_pop_m = 100.0;        // urban daughter spread sigma_pop
  double background_share = 0.3;     // suburban alpha
  int num_clusters = 3;              // suburban C'
  double cluster_sigma_m = 200.0;    // suburban isotropic sigma, equal weights pi_c = 1/C'
  double alpha_m = 0.8;              // Gauss-Markov memory alpha_m (eq. 9)
  double sigma_z_mps = 1.0;          // GM driving noise std sigma_z per axis, m/s
  double reference_speed_mps = 0.5;  // |vbar_c|, drift speed of the cluster reference points
};

// Returns OK, or InvalidArgument naming the first bad field. Every field is checked, whatever the
// layout: num_users, num_hotspots, num_clusters >= 1; sigma_pop_m, cluster_sigma_m > 0;
// background_share, alpha_m in [0, 1]; sigma_z_mps, reference_speed_mps >= 0; all finite.
absl::Status Validate(const UserProcessOptions& o);
// Returns OK, or InvalidArgument naming the bad bound: bounds finite, x_min < x_max, y_min < y_max.
absl::Status Validate(const Area& a);

class UserPopulation {
 public:
  UserPopulation() = default;

  // Draws the M users and the cluster reference points from rng (the env's own stream), replacing
  // any previous population. Allocates; Step does not.
  // REQUIRES: Validate(options).ok() && Validate(area).ok().
  void Reset(const UserProcessOptions& options, const Area& area, Rng& rng);

  // One mobility step of length dt seconds (reference drift, eq. 9, position update), users
  // reflecting at the border of D. O(M + C), no allocation. Never Reset: no users, a no-op.
  // REQUIRES: dt >= 0 and finite.
  void Step(double dt, Rng& rng);

  // Replaces the users by a fixed layout (tests, hand-built deployments) after a Reset: positions
  // 2 x M inside the area; every user becomes a background user (vbar = 0) at rest. The options,
  // area and reference points stay. Allocates when M changes. REQUIRES: Reset was called.
  void Place(const Eigen::Matrix2Xd& positions);

  // User positions q_u, 2 x M, metres; always inside D.
  const Eigen::Matrix2Xd& positions() const { return positions_; }
  // User velocities v_u, 2 x M, m/s.
  const Eigen::Matrix2Xd& velocities() const { return velocities_; }
  // Cluster (hotspot) index per user in [0, C), or -1 for background / rural users.
  const std::vector<int>& cluster() const { return cluster_; }
  // Reference points p_c, 2 x C (C = num_hotspots urban, num_clusters suburban, 0 rural), metres.
  const Eigen::Matrix2Xd& reference_points() const { return reference_points_; }
  // Reference velocities vbar_c, 2 x C, m/s (each of norm reference_speed_mps).
  const Eigen::Matrix2Xd& reference_velocities() const { return reference_velocities_; }
  // M, the number of users (0 before Reset).
  int size() const { return static_cast<int>(positions_.cols()); }
  const UserProcessOptions& options() const { return options_; }
  const Area& area() const { return area_; }

 private:
  UserProcessOptions options_;
  Area area_;
  // Reference points live in [x_min + ref_margin_x_, x_max - ref_margin_x_], likewise in y.
  double ref_margin_x_ = 0.0;
  double ref_margin_y_ = 0.0;
  double noise_gain_ = 0.0;      // sqrt(1 - alpha_m^2) sigma_z, the std of the eq. 9 noise term
  Eigen::Matrix2Xd positions_;   // q_u
  Eigen::Matrix2Xd velocities_;  // v_u
  std::vector<int> cluster_;     // c(u), -1 = background
  Eigen::Matrix2Xd reference_points_;      // p_c
  Eigen::Matrix2Xd reference_velocities_;  // vbar_c
};

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_USERS_H_
