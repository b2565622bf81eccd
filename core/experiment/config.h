// The run configuration: one YAML file (configs/*.yaml) that fixes everything a run does — the
// method, the seed, the swarm, the task chain and every learning hyperparameter — converted by one
// strict, validating converter into a RunConfig (SPEC 1-9; paper Table II gives the defaults).
//
// Key layout (every key optional; a missing key takes its default, the SPEC / Table II values of the
// C++ structs; key names are the struct fields' names):
//
//   run:                        RunConfig
//     method: scfl              a registry name (FindMethod: scfl, fed_mappo, fed_maddpg, ...)
//     seed: 1                   run seed (unsigned 64-bit); also RunOptions.seed
//   env:                        env::SwarmConfig
//     area: {x_min: 0, x_max: 2000, y_min: 0, y_max: 2000}        D, metres
//     num_uavs: 4               N, in [1, 64]
//     h_min_m: 80               C1 range [h_min, h_max], 0 < h_min <= h_max
//     h_max_m: 120
//     h_init_m: 100             initial altitude, in [h_min, h_max]
//     initial_xy: [[500, 500], [1500, 500], [500, 1500], [1500, 1500]]   one [x, y] per UAV
//     d_min_m: 20               C3, 3D distance, >= 0
//     dt_s: 1                   > 0
//     horizon: 200              T_hor, steps per episode, >= 1
//     move_horizontal_m: 10     > 0
//     move_vertical_m: 5        > 0
//     gbs_position: [1000, 1000, 25]                             [x, y, h], metres
//     channel: {carrier_hz: 2e9, bandwidth_hz: 20e6, noise_dbm_per_hz: -174, noise_figure_db: 0,
//               uav_tx_dbm: 23, gbs_tx_dbm: 43, uav_gain_dbi: 2, gbs_gain_dbi: 15, gbs_kappa: 3.5,
//               gbs_d_ref_m: 1, shadowing_sigma_db: 8, rate_threshold_bps: 1e6}
//     propulsion: {p0_w: 79.856, pi_w: 88.628, u_tip_mps: 120, v0_mps: 4.03, d0: 0.6, rho: 1.225,
//                  s: 0.05, area_m2: 0.503}
//     reward: {scheme: local, weights: [0.2, 0.3, 0.8, 1.2, 0.8], penalty_boundary: 0.1,
//              penalty_collision: 0.5}
//                               scheme: SPEC 6's reward.scheme, local | team | difference
//                               (env::RewardScheme; core/env/rewards.h has the formulas);
//                               weights: exactly 5 (ee, fair, load, cov, qos); penalties >= 0;
//                               load_credit: shared (default) | difference (SPEC 6: r_Load =
//                               J_load - J_load_{-i})
//     obs_grid: 3               G, in [1, 15]
//     obs_cell_m: 250           c, > 0
//     state_grid: 8             S, in [1, 64]
//     obs_global_grid: 0        G_g, SPEC 8's obs.global_grid: the GBS's G_g x G_g user map over D
//                               appended to every observation (2 G_g^2 entries); 0 = off, in [0, 16]
//   chain:                      env::TaskChain, the phases in order (default: Urban -> Suburban ->
//                               Rural, M = 100, 100 episodes each)
//     - preset: urban           optional: urban | suburban | rural starts the entry from
//                               env::UrbanPhase / SuburbanPhase / RuralPhase(100, 100); every key
//                               below then overrides it. Without a preset: env::PhaseSpec{}.
//       name: urban             label in results, unique and non-empty
//       environment: urban      Al-Hourani: suburban | urban | dense_urban | highrise
//       episodes: 100           >= 0
//       users_seed: 0           0 = new users every episode; else a fixed layout: every episode
//                               of the phase uses the users of this seed
//       users:                  env::UserProcessOptions
//         layout: thomas        thomas (urban, eq. 6) | gmm (suburban, eq. 7) | poisson (rural, eq. 8)
//         num_users: 100        M, >= 1
//         num_hotspots: 4       C (thomas), >= 1
//         sigma_pop_m: 100      sigma_pop (thomas), > 0
//         background_share: 0.3 alpha (gmm), in [0, 1]
//         num_clusters: 3       C' (gmm), >= 1
//         cluster_sigma_m: 200  sigma (gmm), > 0
//         alpha_m: 0.8          Gauss-Markov memory (eq. 9), in [0, 1]
//         sigma_z_mps: 1        GM noise per axis, >= 0
//         reference_speed_mps: 0.5   drift of the cluster reference points, >= 0
//   training:                   RunOptions
//     interval: 50              aggregation interval, steps, > 0
//     epochs: 10                PPO epochs per interval, > 0
//     minibatch: 64             samples per minibatch (= per federated round), > 0
//     actor_hidden: [128, 128]  widths >= 1 (may be empty)
//     critic_hidden: [128, 128]
//     critic_epochs: 5          >= 0
//     critic_minibatch: 64      > 0
//     actor_lr: 1.0e-4          > 0
//     critic_lr: 1.0e-3         > 0
//     gamma: 0.99               in [0, 1]
//     gae_lambda: 0.95          in [0, 1]
//     cosine_delta: 0.01        delta of eq. 20, in (0, 1]
//     soft_beta: 0.5            Stage 3 soft projection strength (scfl_soft), in [0, 1]
//     normalize_advantages: true   per-minibatch, per-objective advantage normalisation (true |
//                               false, unquoted)
//     gdpo_memory: running      memory of the GBS's global GDPO statistics (eq. 17): running (the
//                               whole chain) | per_task (reset at every task end) | ema
//     gdpo_ema_decay: 0.9       beta of ema (old intervals weigh beta^age), in (0, 1]
//     schedule_horizon: run     clip and entropy schedules over the run | restarted at every task
//     clip_floor: 0             clip = max(clip_floor, annealed clip), in [0, 0.2]
//     entropy_floor: 0          entropy weight = max(entropy_floor, annealed weight), >= 0
//     normalize_observations: true    running observation normalisation, statistics federated
//                               at the GBS (core/experiment/obs_norm.h); false = the first build
//     obs_clip: 10              the normalised observation's clip, > 0
//     normalize_values: true    ValueNorm of the critic's targets (MAPPO)
//     actor_max_grad_norm: 0.5  clip |g| of the actor's loss gradient at the GBS, >= 0 (0 = off)
//     critic_max_grad_norm: 0.5 the same for each critic minibatch, >= 0 (0 = off)
//     rollout_envs: 1           E env copies stepped in lockstep (MAPPO's parallel rollouts), each
//                               with its own chain episode and users: an interval holds E x
//                               interval samples per UAV; in [1, 64]; every phase's episodes and
//                               checkpoint.every_episodes must be multiples of E (the episodes
//                               count over all copies); the central planners run one copy
//                               (these twelve: docs/training.md, "Learning choices")
//     kmeans_altitude_m: 100    static K-means hover altitude, > 0 (clipped into C1 by the baseline)
//   maddpg:                     baselines::FedMaddpgOptions (its sizes num_agents, obs_dim,
//                               state_dim, num_actions are set by the trainer and not configurable)
//     actor_hidden: [128, 128]
//     critic_hidden: [128, 128]
//     activation: tanh          tanh | relu
//     actor_lr: 1.0e-4
//     critic_lr: 1.0e-3
//     gamma: 0.99
//     tau_polyak: 0.01          in (0, 1]
//     temperature: 1            Gumbel-softmax temperature, > 0
//     logit_l2: 1.0e-3          >= 0
//     batch_size: 64            >= 1
//     replay_capacity: 20000    >= batch_size
//     warmup: 1000              in [0, replay_capacity]
//   evaluation:                 EvaluationConfig (SPEC 9): at the end of every phase the run's
//                               current and untrained policies act frozen on every phase of the
//                               chain; rows go to evaluations.csv
//     episodes: 10              per (policy, phase), >= 0 (0 = off)
//     mode: greedy              greedy (argmax) | sampled
//   checkpoint:                 CheckpointConfig: the resume state (core/experiment/resume.h)
//     every_episodes: 1         write it after every this many episodes (and the chain's last),
//                               >= 0; 0 = never (`scfl run --resume` then restarts the chain)
//   federation:                 quorum and rejoin (docs/reliability.md, "Quorum and rejoin")
//     quorum: N                 the fewest learners a round goes on with, in [1, env.num_uavs];
//                               default env.num_uavs (every learner: one that fails or misses its
//                               deadline stops the run, resumable); below N the run goes on with
//                               the learners that answered and takes back the ones that return
//     learner_deadline_s: 30    seconds a learner has to answer one call of the driver (RunSteps:
//                               its whole interval of steps), in (0, 3600]; a learner that misses
//                               it is absent for the rest of the interval (distributed and remote
//                               modes; the env's Step barrier waits twice this long)
//
// Strictness: an unknown or duplicated key at any level, a wrong type (a quoted string or a list
// where a number is expected, a non-integer for an int, a list of the wrong length), an out-of-range
// value or an unknown name (method, environment, layout, preset, activation, reward scheme,
// gdpo_memory, schedule_horizon, evaluation mode) or a boolean other than true / false is
// InvalidArgument whose message starts with the full dotted key, e.g. `training.epochs: must be > 0
// (got -1)`, `env.foo: unknown key`, `chain.1.environment: unknown environment "moon" (...)`,
// `env.reward.scheme: unknown reward scheme "best" (expected local, team or difference)`. List
// entries are keyed by their index (`chain.0.users.num_users`, `env.reward.weights.2`). A YAML
// syntax error names the line and column. After conversion the domain validators
// (env::Validate(SwarmConfig), env::Validate(TaskChain), experiment::Validate(RunOptions),
// baselines::Validate of the Fed-MADDPG options) run too; their errors are returned prefixed with
// the section (`env.`, `chain: `, `training: `, `maddpg: `). Last, a config whose sizes cannot fit
// in this machine's memory is refused naming the key behind the largest part of the estimate
// (core/experiment/memory_budget.h). Nothing is returned partially.
#ifndef SCFL_CORE_EXPERIMENT_CONFIG_H_
#define SCFL_CORE_EXPERIMENT_CONFIG_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "core/experiment/run_options.h"

namespace scfl::experiment {

// Returns the RunOptions a config without keys gives: the struct defaults, with the SPEC chain
// env::DefaultTaskChain() (Urban -> Suburban -> Rural, M = 100, 100 episodes each) and seed 1.
RunOptions DefaultRunOptions();

// The frozen-policy evaluation a run does at the end of every phase (SPEC 9,
// core/experiment/evaluation.h): its current policy and its untrained one on every phase.
struct EvaluationConfig {
  int episodes = 10;     // evaluation episodes per (policy, phase); 0 = no evaluation
  bool sampled = false;  // sample the actions (mode: sampled) instead of the argmax (greedy)
};

// How often a run records the state it can be resumed from (`scfl run --resume`).
struct CheckpointConfig {
  int every_episodes = 1;  // after every this many episodes and the chain's last; 0 = never
};

// How the driver of a distributed or remote run treats its learners (federation.quorum itself is
// RunOptions::quorum: the loop applies it).
struct FederationConfig {
  double learner_deadline_s = 30;  // per call of the driver to a learner, seconds, in (0, 3600]
};

struct RunConfig {
  std::string method = "scfl";                       // a registry name (FindMethod)
  uint64_t seed = 1;                                 // run seed
  RunOptions run = DefaultRunOptions();  // run.seed == seed; run.quorum: federation.quorum
  EvaluationConfig evaluation;
  CheckpointConfig checkpoint;
  FederationConfig federation;
};

// Converts YAML text (the layout above) into a RunConfig. An empty document gives RunConfig{}.
// Errors: InvalidArgument as described above.
absl::StatusOr<RunConfig> ParseRunConfig(std::string_view yaml_text);

// The same, after applying `overrides` in order. Each is "dotted.key=value", e.g.
// "training.epochs=5", "run.method=fed_mappo", "chain.0.episodes=3",
// "env.reward.weights=[0.2,0.3,0.8,1.2,0.8]". The value is parsed as YAML and replaces the node at
// that key in the document's tree (missing maps on the way are created; a list index must exist or
// be the list's length, which appends; a list missing from the document starts as its default); the
// edited tree then goes through the same converter as a file, so an override is checked exactly
// like the file. Errors (InvalidArgument): an override without '=' or with an empty key (naming the
// override), a value that is not valid YAML, a path through a scalar or a bad index (naming the
// key), and every error of the converter (an unknown override key is `KEY: unknown key`).
absl::StatusOr<RunConfig> ParseRunConfig(std::string_view yaml_text,
                                         const std::vector<std::string>& overrides);

// Reads the file at `path` and parses it as ParseRunConfig does. Errors: NotFound if the file
// cannot be read; InvalidArgument "PATH: is a directory, not a config file" and "PATH: the config
// file is empty ..." (nothing but blanks and comments: a file is never the silent default run);
// the parse errors, with " (in PATH)" appended.
absl::StatusOr<RunConfig> LoadRunConfig(const std::string& path);

// The text of the config file at `path`, refused as LoadRunConfig refuses it (unreadable: NotFound;
// a directory or an empty file: InvalidArgument naming the path). The service binaries' --config
// reads through it too.
absl::StatusOr<std::string> ReadConfigFile(const std::string& path);
absl::StatusOr<RunConfig> LoadRunConfig(const std::string& path,
                                        const std::vector<std::string>& overrides);

// Returns the resolved config as YAML in the layout above: every key with its effective value
// (defaults included; chain entries fully written out, without presets). Doubles are written with
// the shortest decimal form that reads back as the same double, so
// ParseRunConfig(ToYaml(c)) reproduces c exactly (every configurable field; the FedMaddpgOptions
// sizes the trainer sets are not part of a config).
std::string ToYaml(const RunConfig& config);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_CONFIG_H_
