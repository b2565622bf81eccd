#include "core/env/swarm_env.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "absl/strings/str_cat.h"

namespace scfl::env {
namespace {

constexpr int kDx[kNumActions] = {0, 1, -1, 0, 0, 0, 0};
constexpr int kDy[kNumActions] = {0, 0, 0, 1, -1, 0, 0};
constexpr int kDh[kNumActions] = {0, 0, 0, 0, 0, 1, -1};

bool Finite(double v) { return std::isfinite(v); }

NetworkParams MakeNetworkParams(const SwarmConfig& c, const LosEnvironment& los) {
  NetworkParams p;
  p.channel = c.channel;
  p.los = los;
  p.gbs_position = c.gbs_position;
  return p;
}

}  // namespace

absl::Status Validate(const SwarmConfig& c) {
  auto bad = [](std::string_view field, std::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat(std::string(field), ": ", std::string(why)));
  };
  if (!(c.area.x_max > c.area.x_min) || !(c.area.y_max > c.area.y_min))
    return bad("area", "x_max/y_max must exceed x_min/y_min");
  if (c.num_uavs < 1 || c.num_uavs > 64) return bad("num_uavs", "must be in [1, 64]");
  if (!(c.h_min_m > 0) || !(c.h_max_m >= c.h_min_m)) return bad("h_min_m/h_max_m", "need 0 < h_min <= h_max");
  if (!(c.h_init_m >= c.h_min_m && c.h_init_m <= c.h_max_m)) return bad("h_init_m", "outside [h_min, h_max]");
  if (static_cast<int>(c.initial_xy.size()) != c.num_uavs)
    return bad("initial_xy", absl::StrCat("has ", c.initial_xy.size(), " positions for ", c.num_uavs, " UAVs"));
  if (!(c.d_min_m >= 0)) return bad("d_min_m", "must be >= 0");
  if (!(c.dt_s > 0)) return bad("dt_s", "must be > 0");
  if (c.horizon < 1) return bad("horizon", "must be >= 1");
  if (!(c.move_horizontal_m > 0) || !(c.move_vertical_m > 0)) return bad("move_*_m", "must be > 0");
  if (!(c.channel.bandwidth_hz > 0)) return bad("channel.bandwidth_hz", "must be > 0");
  if (!(c.channel.carrier_hz > 0)) return bad("channel.carrier_hz", "must be > 0");
  if (!(c.channel.gbs_d_ref_m > 0)) return bad("channel.gbs_d_ref_m", "must be > 0");
  if (!(c.channel.shadowing_sigma_db >= 0)) return bad("channel.shadowing_sigma_db", "must be >= 0");
  if (c.obs_grid < 1 || c.obs_grid > 15) return bad("obs_grid", "must be in [1, 15]");
  if (!(c.obs_cell_m > 0)) return bad("obs_cell_m", "must be > 0");
  if (c.state_grid < 1 || c.state_grid > 64) return bad("state_grid", "must be in [1, 64]");
  if (c.obs_global_grid < 0 || c.obs_global_grid > 16) return bad("obs_global_grid", "must be in [0, 16]");
  if (c.reward.scheme != RewardScheme::kLocal && c.reward.scheme != RewardScheme::kTeam &&
      c.reward.scheme != RewardScheme::kDifference)
    return bad("reward.scheme", "must be local, team or difference");
  if (!(c.reward.penalty_boundary >= 0) || !(c.reward.penalty_collision >= 0))
    return bad("reward.penalty_*", "must be >= 0");
  for (int i = 0; i < c.reward.weights.size(); ++i)
    if (!Finite(c.reward.weights[i])) return bad("reward.weights", "must be finite");
  for (int i = 0; i < c.num_uavs; ++i) {
    const auto& p = c.initial_xy[i];
    if (!(p.x() >= c.area.x_min && p.x() <= c.area.x_max && p.y() >= c.area.y_min && p.y() <= c.area.y_max))
      return bad("initial_xy", absl::StrCat("UAV ", i + 1, " is outside the area (C2)"));
    for (int j = 0; j < i; ++j) {
      if ((p - c.initial_xy[j]).norm() < c.d_min_m)
        return bad("initial_xy", absl::StrCat("UAVs ", j + 1, " and ", i + 1, " are closer than d_min (C3)"));
    }
  }
  return absl::OkStatus();
}

absl::Status Validate(const PhaseSpec& phase) {
  if (phase.name.empty()) return absl::InvalidArgumentError("phase.name: must not be empty");
  if (phase.episodes < 0) return absl::InvalidArgumentError(absl::StrCat("phase ", phase.name, ".episodes: must be >= 0"));
  if (auto s = LosEnvironmentByName(phase.environment); !s.ok())
    return absl::InvalidArgumentError(absl::StrCat("phase ", phase.name, ".environment: ", s.status().message()));
  if (auto s = Validate(phase.users); !s.ok())
    return absl::InvalidArgumentError(absl::StrCat("phase ", phase.name, ".users.", s.message()));
  return absl::OkStatus();
}

int ObservationSize(const SwarmConfig& c) {
  return 6 + 3 * (c.num_uavs - 1) + 2 * c.obs_grid * c.obs_grid + 2 +
         2 * c.obs_global_grid * c.obs_global_grid;
}

int StateSize(const SwarmConfig& c) { return 6 * c.num_uavs + c.state_grid * c.state_grid; }

uint64_t EpisodeSeed(uint64_t run_seed, int episode) {
  return Rng::Stream(run_seed, "env/episode").Child(static_cast<uint64_t>(episode)).Next();
}

SwarmEnv::SwarmEnv(const SwarmConfig& config)
    : config_(config),
      obs_dim_(ObservationSize(config)),
      state_dim_(StateSize(config)),
      network_(MakeNetworkParams(config, *LosEnvironmentByName("urban"))) {
  const int n = config_.num_uavs;
  uavs_.resize(3, n);
  velocity_.setZero(3, n);
  boundary_hits_.assign(n, 0);
  collision_hits_.assign(n, 0);
  result_.observations.setZero(obs_dim_, n);
  result_.state.setZero(state_dim_);
  result_.rewards.setZero(kNumObjectives, n);
  result_.energy_j.setZero(n);
  neighbour_order_.resize(std::max(0, n - 1));
  cell_share_.resize(config_.obs_grid * config_.obs_grid);
  cell_se_.resize(config_.obs_grid * config_.obs_grid);
  global_count_.resize(config_.obs_global_grid * config_.obs_global_grid);
  global_below_.resize(config_.obs_global_grid * config_.obs_global_grid);
  power_w_.setZero(n);
  local_coverage_.setZero(n);
}

absl::StatusOr<SwarmEnv> SwarmEnv::Create(const SwarmConfig& config) {
  if (auto s = Validate(config); !s.ok()) return s;
  return SwarmEnv(config);
}

absl::Status SwarmEnv::Reset(uint64_t seed, const PhaseSpec& phase) {
  if (auto s = Validate(phase); !s.ok()) return s;
  phase_ = phase;
  network_ = NetworkModel(MakeNetworkParams(config_, *LosEnvironmentByName(phase.environment)));
  const uint64_t user_seed = phase.users_seed != 0 ? phase.users_seed : seed;  // fixed layout
  user_rng_ = Rng::Stream(user_seed, "env/users");
  users_.Reset(phase.users, config_.area, user_rng_);
  Rng shadow_rng = Rng::Stream(user_seed, "env/shadowing");
  const int m = users_.size();
  shadowing_gain_.resize(m);
  for (int u = 0; u < m; ++u) {
    shadowing_gain_[u] = NetworkModel::ShadowingGain(shadow_rng.Normal(0.0, config_.channel.shadowing_sigma_db));
  }
  for (int i = 0; i < config_.num_uavs; ++i) {
    uavs_.col(i) << config_.initial_xy[i].x(), config_.initial_xy[i].y(), config_.h_init_m;
  }
  velocity_.setZero();
  std::fill(boundary_hits_.begin(), boundary_hits_.end(), 0);
  std::fill(collision_hits_.begin(), collision_hits_.end(), 0);
  t_ = 0;
  started_ = true;
  Observe();
  result_.done = false;
  return absl::OkStatus();
}

absl::Status SwarmEnv::SetUavPositions(const Eigen::Matrix3Xd& p) {
  const int n = config_.num_uavs;
  if (p.cols() != n) return absl::InvalidArgumentError(absl::StrCat("positions: expected ", n, " UAVs"));
  for (int i = 0; i < n; ++i) {
    if (!p.col(i).allFinite()) return absl::InvalidArgumentError(absl::StrCat("positions: UAV ", i + 1, " is not finite"));
    if (p(2, i) < config_.h_min_m || p(2, i) > config_.h_max_m)
      return absl::InvalidArgumentError(absl::StrCat("positions: UAV ", i + 1, " breaks C1"));
    if (p(0, i) < config_.area.x_min || p(0, i) > config_.area.x_max || p(1, i) < config_.area.y_min ||
        p(1, i) > config_.area.y_max)
      return absl::InvalidArgumentError(absl::StrCat("positions: UAV ", i + 1, " breaks C2"));
    for (int j = 0; j < i; ++j)
      if ((p.col(i) - p.col(j)).norm() < config_.d_min_m)
        return absl::InvalidArgumentError(absl::StrCat("positions: UAVs ", j + 1, " and ", i + 1, " break C3"));
  }
  uavs_ = p;
  if (started_) Observe();
  return absl::OkStatus();
}

absl::Status SwarmEnv::SetUsers(const Eigen::Matrix2Xd& p, const Eigen::VectorXd& shadowing_db) {
  if (!started_) return absl::FailedPreconditionError("SetUsers before reset");
  if (shadowing_db.size() != p.cols())
    return absl::InvalidArgumentError(absl::StrCat("shadowing_db: expected ", p.cols(), " values (one per user), got ",
                                                   shadowing_db.size()));
  for (int u = 0; u < p.cols(); ++u) {
    if (!p.col(u).allFinite() || p(0, u) < config_.area.x_min || p(0, u) > config_.area.x_max ||
        p(1, u) < config_.area.y_min || p(1, u) > config_.area.y_max)
      return absl::InvalidArgumentError(absl::StrCat("positions: user ", u, " is not inside the area"));
    if (!std::isfinite(shadowing_db[u]))
      return absl::InvalidArgumentError(absl::StrCat("shadowing_db: user ", u, " is not finite"));
  }
  users_.Place(p);
  shadowing_gain_.resize(p.cols());
  for (int u = 0; u < p.cols(); ++u) shadowing_gain_[u] = NetworkModel::ShadowingGain(shadowing_db[u]);
  Observe();
  return absl::OkStatus();
}

void SwarmEnv::MoveUavs(const std::vector<int>& actions) {
  const int n = config_.num_uavs;
  const double dmin2 = config_.d_min_m * config_.d_min_m;
  for (int i = 0; i < n; ++i) {
    const int a = actions[i];
    Eigen::Vector3d old = uavs_.col(i);
    Eigen::Vector3d want = old + Eigen::Vector3d(kDx[a] * config_.move_horizontal_m,
                                                 kDy[a] * config_.move_horizontal_m,
                                                 kDh[a] * config_.move_vertical_m);
    Eigen::Vector3d next(std::clamp(want.x(), config_.area.x_min, config_.area.x_max),
                         std::clamp(want.y(), config_.area.y_min, config_.area.y_max),
                         std::clamp(want.z(), config_.h_min_m, config_.h_max_m));  // C1, C2
    boundary_hits_[i] = (next != want) ? 1 : 0;
    collision_hits_[i] = 0;
    if (next != old) {
      for (int j = 0; j < n; ++j) {
        if (j != i && (next - uavs_.col(j)).squaredNorm() < dmin2) {  // C3: cancel, hover
          next = old;
          collision_hits_[i] = 1;
          break;
        }
      }
    }
    velocity_.col(i) = (next - old) / config_.dt_s;
    uavs_.col(i) = next;
  }
}

absl::StatusOr<const StepResult*> SwarmEnv::Step(const std::vector<int>& actions) {
  if (!started_) return absl::FailedPreconditionError("step before reset");
  if (result_.done) return absl::FailedPreconditionError("step after the episode ended; reset first");
  if (static_cast<int>(actions.size()) != config_.num_uavs)
    return absl::InvalidArgumentError(
        absl::StrCat("actions: expected ", config_.num_uavs, " actions, got ", actions.size()));
  for (size_t i = 0; i < actions.size(); ++i)
    if (actions[i] < 0 || actions[i] >= kNumActions)
      return absl::InvalidArgumentError(
          absl::StrCat("actions[", i, "]: ", actions[i], " is not an action in [0, ", kNumActions, ")"));
  MoveUavs(actions);
  users_.Step(config_.dt_s, user_rng_);
  ++t_;
  Observe();
  result_.done = t_ >= config_.horizon;
  return &result_;
}

int SwarmEnv::GridCell(const Eigen::Vector2d& q, int cells) const {
  const double span_x = config_.area.x_max - config_.area.x_min;
  const double span_y = config_.area.y_max - config_.area.y_min;
  int cx = static_cast<int>((q.x() - config_.area.x_min) / span_x * cells);
  int cy = static_cast<int>((q.y() - config_.area.y_min) / span_y * cells);
  cx = std::clamp(cx, 0, cells - 1);  // the far border belongs to the last cell
  cy = std::clamp(cy, 0, cells - 1);
  return cy * cells + cx;
}

void SwarmEnv::Observe() {
  const int n = config_.num_uavs;
  const int m = users_.size();
  network_.Evaluate(uavs_, users_.positions(), shadowing_gain_, &snapshot_);
  result_.kpis = network_.ComputeKpis(snapshot_);

  // Raw reward vectors (SPEC 6, core/env/rewards.h).
  const auto& ch = config_.channel;
  const double p_tx_w = DbmToMw(ch.uav_tx_dbm) / 1000.0;
  for (int i = 0; i < n; ++i) {
    const double speed = velocity_.col(i).head<2>().norm();
    power_w_[i] = PropulsionPowerW(speed, config_.propulsion) + p_tx_w;
    result_.energy_j[i] = power_w_[i] * config_.dt_s;
  }
  reward_model_.Compute(config_.reward, ch, snapshot_, result_.kpis, power_w_, boundary_hits_,
                        collision_hits_, &result_.rewards, &local_coverage_);
  const auto& w = config_.reward.weights;
  int boundary = 0, collision = 0;
  result_.total_reward = 0.0;
  for (int i = 0; i < n; ++i) {
    boundary += boundary_hits_[i];
    collision += collision_hits_[i];
    result_.total_reward += w.dot(result_.rewards.col(i));
  }
  result_.violations_boundary = boundary;
  result_.violations_collision = collision;

  // Observations o_i.
  const double span_x = config_.area.x_max - config_.area.x_min;
  const double span_y = config_.area.y_max - config_.area.y_min;
  const double span_h = std::max(config_.h_max_m - config_.h_min_m, 1e-9);
  // Own position and velocity, normalised; shared by o_i and s(t).
  auto kinematics = [&](int i) {
    Eigen::Matrix<double, 6, 1> k;
    k << (uavs_(0, i) - config_.area.x_min) / span_x, (uavs_(1, i) - config_.area.y_min) / span_y,
        (uavs_(2, i) - config_.h_min_m) / span_h, velocity_(0, i) * config_.dt_s / config_.move_horizontal_m,
        velocity_(1, i) * config_.dt_s / config_.move_horizontal_m,
        velocity_(2, i) * config_.dt_s / config_.move_vertical_m;
    return k;
  };
  // The global map over D (SPEC 8, obs.global_grid): users per cell and those below R_th.
  const int gg = config_.obs_global_grid;
  if (gg > 0) {
    std::fill(global_count_.begin(), global_count_.end(), 0.0);
    std::fill(global_below_.begin(), global_below_.end(), 0.0);
    const double r_th = ch.rate_threshold_bps;
    for (int u = 0; u < m; ++u) {
      const int c = GridCell(users_.positions().col(u), gg);
      global_count_[c] += 1.0;
      global_below_[c] += snapshot_.rate_bps[u] < r_th ? 1.0 : 0.0;
    }
    for (int c = 0; c < gg * gg; ++c) {  // counts -> shares
      global_below_[c] = global_count_[c] > 0 ? global_below_[c] / global_count_[c] : 0.0;
      global_count_[c] = m > 0 ? global_count_[c] / m : 0.0;
    }
  }
  const int g = config_.obs_grid;
  const double cell = config_.obs_cell_m;
  const double half = 0.5 * g * cell;
  for (int i = 0; i < n; ++i) {
    auto o = result_.observations.col(i);
    int idx = 0;
    o.segment<6>(idx) = kinematics(i);
    idx += 6;
    int cnt = 0;
    for (int j = 0; j < n; ++j)
      if (j != i) neighbour_order_[cnt++] = j;
    std::sort(neighbour_order_.begin(), neighbour_order_.end(), [&](int a, int b) {
      const double da = (uavs_.col(a) - uavs_.col(i)).squaredNorm();
      const double db = (uavs_.col(b) - uavs_.col(i)).squaredNorm();
      return da < db || (da == db && a < b);
    });
    for (int j : neighbour_order_) {
      o[idx++] = (uavs_(0, j) - uavs_(0, i)) / span_x;
      o[idx++] = (uavs_(1, j) - uavs_(1, i)) / span_y;
      o[idx++] = (uavs_(2, j) - uavs_(2, i)) / span_h;
    }
    std::fill(cell_share_.begin(), cell_share_.end(), 0.0);
    std::fill(cell_se_.begin(), cell_se_.end(), 0.0);
    const double x0 = uavs_(0, i) - half, y0 = uavs_(1, i) - half;
    for (int u = 0; u < m; ++u) {
      const double cx = (users_.positions()(0, u) - x0) / cell;
      const double cy = (users_.positions()(1, u) - y0) / cell;
      if (cx < 0 || cy < 0 || cx >= g || cy >= g) continue;
      const int c = static_cast<int>(cy) * g + static_cast<int>(cx);
      const double p = snapshot_.rx_mw(u, i + 1);
      const double sinr = p / (snapshot_.noise_mw + snapshot_.total_mw[u] - p);
      cell_share_[c] += 1.0;
      cell_se_[c] += std::log2(1.0 + sinr);
    }
    for (int c = 0; c < g * g; ++c) {
      o[idx++] = m > 0 ? cell_share_[c] / m : 0.0;
      o[idx++] = cell_share_[c] > 0 ? cell_se_[c] / cell_share_[c] / 10.0 : 0.0;
    }
    o[idx++] = m > 0 ? static_cast<double>(snapshot_.loads[i + 1]) / m : 0.0;
    o[idx++] = local_coverage_[i];  // the local r_Cov before penalties, in every reward scheme
    // The GBS's map of D (obs_global_grid > 0), the same for every UAV.
    for (int c = 0; c < gg * gg; ++c) {
      o[idx++] = global_count_[c];
      o[idx++] = global_below_[c];
    }
  }

  // Global state s(t).
  auto& s = result_.state;
  int idx = 0;
  for (int i = 0; i < n; ++i) {
    s.segment<6>(idx) = kinematics(i);
    idx += 6;
  }
  const int sg = config_.state_grid;
  auto grid = s.segment(idx, sg * sg);
  grid.setZero();
  for (int u = 0; u < m; ++u) grid[GridCell(users_.positions().col(u), sg)] += 1.0;
  if (m > 0) grid /= m;
}

}  // namespace scfl::env
