#include "core/env/users.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"

namespace scfl::env {
namespace {

// Urban hotspots stay this many sigma_pop inside D; suburban centres this many sigma.
constexpr double kUrbanMarginSigmas = 2.0;
constexpr double kSuburbanMarginSigmas = 1.0;
// A truncated-Gaussian draw gives up after this many rejections and clamps into D. The centre is
// inside D, so each try is accepted with probability >= 1/4: the cap is never reached in practice.
constexpr int kMaxRedraws = 1000;

absl::Status Bad(const char* field, double value, const char* rule) {
  return absl::InvalidArgumentError(
      absl::StrCat("UserProcessOptions.", field, " = ", value, ": must be ", rule));
}

// Mirrors *q into [lo, hi] as a ball bouncing between two walls would be, negating *v on each odd
// number of bounces. Handles any overshoot (a step longer than the interval folds repeatedly).
// REQUIRES: lo <= hi. A degenerate interval pins *q at lo and stops *v.
inline void Reflect(double lo, double hi, double* q, double* v) {
  if (*q >= lo && *q <= hi) return;
  const double width = hi - lo;
  if (!(width > 0.0)) {
    *q = lo;
    *v = 0.0;
    return;
  }
  if (*q < lo && *q >= lo - width) {  // the common case: one bounce off the low wall
    *q = 2.0 * lo - *q;
    *v = -*v;
  } else if (*q > hi && *q <= hi + width) {  // one bounce off the high wall
    *q = 2.0 * hi - *q;
    *v = -*v;
  } else {  // many bounces: the position is a triangle wave (period 2 width) of the unfolded one
    double d = std::fmod(*q - lo, 2.0 * width);
    if (d < 0.0) d += 2.0 * width;
    if (d > width) {  // on a descending edge: an odd number of bounces
      *q = lo + (2.0 * width - d);
      *v = -*v;
    } else {
      *q = lo + d;
    }
  }
  *q = std::clamp(*q, lo, hi);  // guards the last ulp of the mirror arithmetic
}

// Margin that keeps reference points `sigmas` sigma inside D, cut to a quarter of the side.
double Margin(double sigma, double sigmas, double side) {
  return std::min(sigmas * sigma, 0.25 * side);
}

// A point of centre + N(0, sigma^2 I) redrawn while outside `area` (a Gaussian truncated to D).
void DrawTruncatedGaussian(double cx, double cy, double sigma, const Area& area, Rng& rng,
                           double* x, double* y) {
  for (int attempt = 0; attempt < kMaxRedraws; ++attempt) {
    *x = cx + sigma * rng.Normal();
    *y = cy + sigma * rng.Normal();
    if (*x >= area.x_min && *x <= area.x_max && *y >= area.y_min && *y <= area.y_max) return;
  }
  *x = std::clamp(*x, area.x_min, area.x_max);
  *y = std::clamp(*y, area.y_min, area.y_max);
}

}  // namespace

absl::Status Validate(const UserProcessOptions& o) {
  if (o.layout != UserLayout::kUrban && o.layout != UserLayout::kSuburban &&
      o.layout != UserLayout::kRural) {
    return Bad("layout", static_cast<int>(o.layout), "kUrban, kSuburban or kRural");
  }
  if (o.num_users < 1) return Bad("num_users", o.num_users, ">= 1");
  if (o.num_hotspots < 1) return Bad("num_hotspots", o.num_hotspots, ">= 1");
  if (!(o.sigma_pop_m > 0.0) || !std::isfinite(o.sigma_pop_m)) {
    return Bad("sigma_pop_m", o.sigma_pop_m, "finite and > 0");
  }
  if (!(o.background_share >= 0.0 && o.background_share <= 1.0)) {
    return Bad("background_share", o.background_share, "in [0, 1]");
  }
  if (o.num_clusters < 1) return Bad("num_clusters", o.num_clusters, ">= 1");
  if (!(o.cluster_sigma_m > 0.0) || !std::isfinite(o.cluster_sigma_m)) {
    return Bad("cluster_sigma_m", o.cluster_sigma_m, "finite and > 0");
  }
  if (!(o.alpha_m >= 0.0 && o.alpha_m <= 1.0)) return Bad("alpha_m", o.alpha_m, "in [0, 1]");
  if (!(o.sigma_z_mps >= 0.0) || !std::isfinite(o.sigma_z_mps)) {
    return Bad("sigma_z_mps", o.sigma_z_mps, "finite and >= 0");
  }
  if (!(o.reference_speed_mps >= 0.0) || !std::isfinite(o.reference_speed_mps)) {
    return Bad("reference_speed_mps", o.reference_speed_mps, "finite and >= 0");
  }
  return absl::OkStatus();
}

absl::Status Validate(const Area& a) {
  const double bounds[] = {a.x_min, a.x_max, a.y_min, a.y_max};
  const char* names[] = {"x_min", "x_max", "y_min", "y_max"};
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(bounds[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("Area.", names[i], " = ", bounds[i], ": must be finite"));
    }
  }
  if (!(a.x_min < a.x_max)) {
    return absl::InvalidArgumentError(
        absl::StrCat("Area.x_max = ", a.x_max, ": must be > x_min = ", a.x_min));
  }
  if (!(a.y_min < a.y_max)) {
    return absl::InvalidArgumentError(
        absl::StrCat("Area.y_max = ", a.y_max, ": must be > y_min = ", a.y_min));
  }
  return absl::OkStatus();
}

void UserPopulation::Reset(const UserProcessOptions& options, const Area& area, Rng& rng) {
  options_ = options;
  area_ = area;
  const int m = options.num_users;
  const double width = area.x_max - area.x_min;
  const double height = area.y_max - area.y_min;
  noise_gain_ = std::sqrt(1.0 - options.alpha_m * options.alpha_m) * options.sigma_z_mps;

  int num_refs = 0;
  double sigma = 0.0;  // spread of a user around its reference point
  switch (options.layout) {
    case UserLayout::kUrban:
      num_refs = options.num_hotspots;
      sigma = options.sigma_pop_m;
      ref_margin_x_ = Margin(sigma, kUrbanMarginSigmas, width);
      ref_margin_y_ = Margin(sigma, kUrbanMarginSigmas, height);
      break;
    case UserLayout::kSuburban:
      num_refs = options.num_clusters;
      sigma = options.cluster_sigma_m;
      ref_margin_x_ = Margin(sigma, kSuburbanMarginSigmas, width);
      ref_margin_y_ = Margin(sigma, kSuburbanMarginSigmas, height);
      break;
    case UserLayout::kRural:
      ref_margin_x_ = ref_margin_y_ = 0.0;
      break;
  }

  // Reference points p_c and their drift velocities vbar_c.
  reference_points_.resize(2, num_refs);
  reference_velocities_.resize(2, num_refs);
  for (int c = 0; c < num_refs; ++c) {
    reference_points_(0, c) = rng.Uniform(area.x_min + ref_margin_x_, area.x_max - ref_margin_x_);
    reference_points_(1, c) = rng.Uniform(area.y_min + ref_margin_y_, area.y_max - ref_margin_y_);
    const double theta = rng.Uniform(0.0, 2.0 * std::numbers::pi);
    reference_velocities_(0, c) = options.reference_speed_mps * std::cos(theta);
    reference_velocities_(1, c) = options.reference_speed_mps * std::sin(theta);
  }

  positions_.resize(2, m);
  velocities_.resize(2, m);
  cluster_.assign(m, -1);
  for (int u = 0; u < m; ++u) {
    int c = -1;
    if (options.layout == UserLayout::kUrban) {
      c = static_cast<int>(rng.UniformInt(num_refs));  // equal weights 1/C (eq. 6)
    } else if (options.layout == UserLayout::kSuburban) {
      if (rng.Uniform() >= options.background_share) {   // background w.p. alpha (eq. 7)
        c = static_cast<int>(rng.UniformInt(num_refs));  // pi_c = 1/C'
      }
    }
    cluster_[u] = c;
    double x, y;
    if (c >= 0) {
      DrawTruncatedGaussian(reference_points_(0, c), reference_points_(1, c), sigma, area, rng, &x,
                            &y);
    } else {
      x = rng.Uniform(area.x_min, area.x_max);  // uniform over D (eqs. 7, 8)
      y = rng.Uniform(area.y_min, area.y_max);
    }
    positions_(0, u) = x;
    positions_(1, u) = y;
    // Stationary law of eq. 9 for constant vbar_c: vbar_c + N(0, sigma_z^2 I).
    const double vbar_x = c >= 0 ? reference_velocities_(0, c) : 0.0;
    const double vbar_y = c >= 0 ? reference_velocities_(1, c) : 0.0;
    velocities_(0, u) = vbar_x + options.sigma_z_mps * rng.Normal();
    velocities_(1, u) = vbar_y + options.sigma_z_mps * rng.Normal();
  }
}

void UserPopulation::Place(const Eigen::Matrix2Xd& positions) {
  positions_ = positions;
  velocities_.setZero(2, positions.cols());
  cluster_.assign(positions.cols(), -1);
}

void UserPopulation::Step(double dt, Rng& rng) {
  // 1. Reference points drift and bounce inside their shrunk box (RPGM group motion).
  const double rx_lo = area_.x_min + ref_margin_x_, rx_hi = area_.x_max - ref_margin_x_;
  const double ry_lo = area_.y_min + ref_margin_y_, ry_hi = area_.y_max - ref_margin_y_;
  const int num_refs = static_cast<int>(reference_points_.cols());
  for (int c = 0; c < num_refs; ++c) {
    double* p = reference_points_.col(c).data();
    double* vbar = reference_velocities_.col(c).data();
    p[0] += vbar[0] * dt;
    p[1] += vbar[1] * dt;
    Reflect(rx_lo, rx_hi, &p[0], &vbar[0]);
    Reflect(ry_lo, ry_hi, &p[1], &vbar[1]);
  }

  // 2. Gauss-Markov velocities (eq. 9), position update, reflection at the border of D.
  const double alpha_m = options_.alpha_m;
  const double one_minus_alpha = 1.0 - alpha_m;
  const int m = size();
  double* q = positions_.data();
  double* v = velocities_.data();
  const double* vbar_all = reference_velocities_.data();
  for (int u = 0; u < m; ++u) {
    const int c = cluster_[u];
    const double vbar_x = c >= 0 ? vbar_all[2 * c] : 0.0;
    const double vbar_y = c >= 0 ? vbar_all[2 * c + 1] : 0.0;
    const double z_x = rng.Normal();
    const double z_y = rng.Normal();
    double* qu = q + 2 * u;
    double* vu = v + 2 * u;
    vu[0] = alpha_m * vu[0] + one_minus_alpha * vbar_x + noise_gain_ * z_x;  // eq. 9
    vu[1] = alpha_m * vu[1] + one_minus_alpha * vbar_y + noise_gain_ * z_y;  // eq. 9
    qu[0] += vu[0] * dt;  // q_u(t) = q_u(t-1) + v_u(t) dt
    qu[1] += vu[1] * dt;
    Reflect(area_.x_min, area_.x_max, &qu[0], &vu[0]);
    Reflect(area_.y_min, area_.y_max, &qu[1], &vu[1]);
  }
}

}  // namespace scfl::env
