// The multi-UAV swarm environment (paper Sections III and IV-B, SPEC 1-6).
//
// One episode: Reset(seed, phase) draws the users of the phase and their shadowing from the env's own
// random streams (no action influences them, so every method sees the same users for a seed: SPEC 9),
// places the UAVs at their initial positions, and Step(actions) advances dt with one discrete action
// per UAV:
//   1. moves are applied in UAV index order; C1/C2 clip the position into range (a violation when
//      clipping changed the move); a move that would bring a UAV closer than d_min to another UAV
//      (already-moved UAVs at their new positions, the others at their current ones) is cancelled and
//      the UAV hovers (a C3 violation). This keeps C1-C3 true at every step;
//   2. users move (RPGM + Gauss-Markov, eq. 9);
//   3. the network is evaluated (association, SINR, rates, KPIs) at the new positions;
//   4. per-UAV raw reward vectors, observations and the global state are formed.
//
// Rewards (SPEC 6; five components r_EE, r_Fair, r_Load, r_Cov, r_QoS; core/env/rewards.h gives
// the formulas): RewardParams::scheme selects
//   local      (default) each UAV's own users: r_Fair = JFI of their rates, r_Cov = their covered
//              share, r_QoS = -max(0, R_th - their min rate) / R_th;
//   team       the network KPIs shared by all: J_rate, P_cov, -max(0, R_th - R_min) / R_th;
//   difference what UAV i adds to them: X - X_{-i}, X_{-i} being the KPI with UAV i removed;
// r_EE (Mbit/J of UAV i) and r_Load (J_load) are the same in every scheme. Every scheme subtracts
// penalty_boundary x (C1/C2 violations of UAV i) from r_Cov and penalty_collision x (C3 violations
// of UAV i) from r_QoS. Total system reward of a step = sum_i w . r_i.
//
// Observation o_i (fixed size 6 + 3(N-1) + 2 G^2 + 2 + 2 G_g^2, all roughly in [-1, 1]):
//   own position (x/X, y/Y, (h-H_min)/(H_max-H_min)), own velocity (vx/dh, vy/dh, vh/dv) with dh, dv
//   the move sizes; the other UAVs' relative positions (dx/X, dy/Y, dh/(H_max-H_min)), nearest first;
//   a G x G grid of cells of size c centred on the UAV: per cell the share of all users in it and the
//   mean spectral efficiency log2(1 + SINR) / 10 those users would get from UAV i (the channel
//   conditions in its footprint); then the UAV's load share M_i / M and its coverage share (the
//   share of its users at or above R_th, 0 when it serves none: the local r_Cov before penalties,
//   whatever the reward scheme);
//   then, when obs_global_grid = G_g > 0 (SPEC 8's option obs.global_grid), the map the GBS
//   broadcasts: a G_g x G_g grid over the whole area D (cells row-major, y then x, as the state
//   grid; users on the far border in the last cell), per cell the share of all M users inside it
//   (count / M) and the share of the cell's users whose rate is below R_th (0 for an empty cell),
//   interleaved per cell. The env forms it from the network it evaluates, which is what the GBS
//   would broadcast (it knows every association and rate); the same values go to every UAV.
// Global state s(t) (size 6N + S^2): all UAV positions and velocities, normalised as above, and the
//   user occupancy over an S x S grid of D (counts / M).
#ifndef SCFL_CORE_ENV_SWARM_ENV_H_
#define SCFL_CORE_ENV_SWARM_ENV_H_

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/random.h"
#include "core/env/channel.h"
#include "core/env/energy.h"
#include "core/env/network.h"
#include "core/env/rewards.h"
#include "core/env/users.h"

namespace scfl::env {

inline constexpr int kNumActions = 7;  // hover, +x, -x, +y, -y, +h, -h
// What a UAV whose learner is absent does (quorum and rejoin, docs/reliability.md): it stays where
// it is, at hover power (PropulsionPowerW(0) = P0 + Pi).
inline constexpr int kHoverAction = 0;
// kNumObjectives, kObjectiveNames, RewardScheme and RewardParams: core/env/rewards.h.

// One phase of the task chain: a user process, a channel environment, a number of episodes.
struct PhaseSpec {
  std::string name = "urban";            // label used in results
  UserProcessOptions users;              // layout, M, cluster parameters, mobility
  std::string environment = "urban";     // Al-Hourani environment of the UAV links
  int episodes = 100;
  // 0: every episode draws new users from its own seed (the paper). Otherwise a fixed layout: every
  // episode of the phase (training and evaluation alike) draws its users, shadowing and mobility
  // from this seed, so the phase is one scenario played again and again (small learning tasks).
  uint64_t users_seed = 0;
};

struct SwarmConfig {
  Area area;                                  // D
  int num_uavs = 4;                           // N
  double h_min_m = 80.0, h_max_m = 120.0;     // C1
  double h_init_m = 100.0;
  std::vector<Eigen::Vector2d> initial_xy = {{500, 500}, {1500, 500}, {500, 1500}, {1500, 1500}};
  double d_min_m = 20.0;                      // C3, 3D distance
  double dt_s = 1.0;
  int horizon = 200;                          // T_hor
  double move_horizontal_m = 10.0;
  double move_vertical_m = 5.0;
  ChannelParams channel;
  Eigen::Vector3d gbs_position{1000.0, 1000.0, 25.0};
  PropulsionParams propulsion;
  RewardParams reward;
  int obs_grid = 3;          // G
  double obs_cell_m = 250.0; // c
  int state_grid = 8;        // S
  // G_g, SPEC 8's obs.global_grid: 0 = off (the default by measurement: with the difference
  // scheme a 4 x 4 map did not help, docs/learning.md), else in [1, 16].
  int obs_global_grid = 0;
};

// Checks a config (ranges, sizes, C1-C3 of the initial positions); names the bad field.
absl::Status Validate(const SwarmConfig& config);
absl::Status Validate(const PhaseSpec& phase);

int ObservationSize(const SwarmConfig& config);
int StateSize(const SwarmConfig& config);

// What one step returns. Reused between steps (no allocation after the first).
struct StepResult {
  Eigen::MatrixXd observations;  // obs_dim x N, o_i(t+1)
  Eigen::VectorXd state;         // s(t+1)
  Eigen::MatrixXd rewards;       // K x N raw reward vectors r_i
  Kpis kpis;                     // network KPIs at t+1
  double total_reward = 0.0;     // sum_i w . r_i
  Eigen::VectorXd energy_j;      // N: (P_fly + P_tx) dt per UAV
  int violations_boundary = 0;   // C1/C2 clips this step
  int violations_collision = 0;  // C3 cancellations this step
  bool done = false;             // t reached the horizon
};

class SwarmEnv {
 public:
  // REQUIRES: Validate(config).ok().
  explicit SwarmEnv(const SwarmConfig& config);
  static absl::StatusOr<SwarmEnv> Create(const SwarmConfig& config);

  // Starts an episode of `phase` with users drawn from the streams of `seed`. Returns
  // InvalidArgument for an invalid phase (nothing changes then).
  absl::Status Reset(uint64_t seed, const PhaseSpec& phase);

  // Advances one step. actions: one per UAV in [0, 7). Returns InvalidArgument (and changes nothing)
  // on a wrong count or value, FailedPrecondition before Reset or after the episode ended.
  absl::StatusOr<const StepResult*> Step(const std::vector<int>& actions);

  const SwarmConfig& config() const { return config_; }
  int num_uavs() const { return config_.num_uavs; }
  int obs_dim() const { return obs_dim_; }
  int state_dim() const { return state_dim_; }
  int t() const { return t_; }
  const Eigen::Matrix3Xd& uav_positions() const { return uavs_; }
  const UserPopulation& users() const { return users_; }
  const NetworkSnapshot& snapshot() const { return snapshot_; }
  // Observations and state of the current time step (valid after Reset).
  const StepResult& last() const { return result_; }

  // Sets the UAV positions directly (tests, placement baselines). Returns InvalidArgument if they
  // break C1-C3; nothing changes then.
  absl::Status SetUavPositions(const Eigen::Matrix3Xd& positions);

  // Replaces the users of the current episode by a fixed layout (tests, hand-built deployments):
  // positions 2 x M inside D, shadowing_db the GBS shadowing draw chi_sh of each user (M values, dB).
  // The users become background users at rest (they then move by eq. 9 with vbar = 0); the network,
  // rewards and observations are re-evaluated. Returns FailedPrecondition before Reset and
  // InvalidArgument for bad input (nothing changes then).
  absl::Status SetUsers(const Eigen::Matrix2Xd& positions, const Eigen::VectorXd& shadowing_db);

  // The linear GBS shadowing factor of each user (NetworkModel::ShadowingGain of its draw).
  const Eigen::VectorXd& shadowing_gain() const { return shadowing_gain_; }
  // The network model of the current phase (its channel environment).
  const NetworkModel& network() const { return network_; }
  // The reward model of the last step; its counterfactuals under the difference scheme.
  const RewardModel& reward_model() const { return reward_model_; }

 private:
  void MoveUavs(const std::vector<int>& actions);
  void Observe();
  // The cell of an S x S (or G_g x G_g) grid over D that holds point q: row-major, y then x.
  int GridCell(const Eigen::Vector2d& q, int cells) const;

  SwarmConfig config_;
  int obs_dim_ = 0, state_dim_ = 0;
  NetworkModel network_;
  PhaseSpec phase_;
  Rng user_rng_;
  UserPopulation users_;
  Eigen::VectorXd shadowing_gain_;
  Eigen::Matrix3Xd uavs_;
  Eigen::Matrix3Xd velocity_;
  std::vector<int> boundary_hits_, collision_hits_;
  NetworkSnapshot snapshot_;
  StepResult result_;
  std::vector<int> neighbour_order_;
  std::vector<double> cell_share_, cell_se_;
  std::vector<double> global_count_, global_below_;  // G_g^2 cells: user share, share below R_th
  Eigen::VectorXd power_w_;         // N: P_fly(V_i) + P_tx of this step
  Eigen::VectorXd local_coverage_;  // N: the local r_Cov before penalties (the observation's last entry)
  RewardModel reward_model_;
  int t_ = 0;
  bool started_ = false;
};

// The seed of episode `episode` (0-based, counted over the whole chain) of a run.
uint64_t EpisodeSeed(uint64_t run_seed, int episode);

}  // namespace scfl::env

#endif  // SCFL_CORE_ENV_SWARM_ENV_H_
