# The paper's experiment (Section VI, Table II "Simulation Parameters and SCFL Hyperparameters"),
# with every value written out. Values the table leaves open are SPEC.md's (marked "SPEC n").
# Key layout and ranges: core/experiment/config.h. Override any key with --set KEY=VALUE, e.g.
#   --set run.seed=3   (Table II "Independent Runs": 10 -> seeds 1..10)
#   --set chain.2.users.num_users=140   (Table II "User Density (M)": 40, 60, ..., 140; Fig. 5)

run:
  method: scfl
  seed: 1                        # Table II "Episodes per Phase / Independent Runs": run 1 of 10

env:
  area: {x_min: 0, x_max: 2000, y_min: 0, y_max: 2000}   # Table II "Service Area": 2 x 2 km^2
  num_uavs: 4                    # Table II "Number of UAVs (N)": 4
  h_min_m: 80                    # Table II "UAV Altitude Range [H_min, H_max]": [80, 120] m
  h_max_m: 120
  h_init_m: 100                  # SPEC 1
  initial_xy: [[500, 500], [1500, 500], [500, 1500], [1500, 1500]]   # SPEC 1
  d_min_m: 20                    # SPEC 1, C3
  dt_s: 1                        # SPEC 5
  horizon: 200                   # Table II "Steps per Episode (T_hor)": 200
  move_horizontal_m: 10          # SPEC 5
  move_vertical_m: 5             # SPEC 5
  gbs_position: [1000, 1000, 25] # SPEC 1
  channel:
    carrier_hz: 2e9              # Table II "Carrier Freq. (f_c) / Bandwidth (B)": 2 GHz
    bandwidth_hz: 20e6           #   ... / 20 MHz
    noise_dbm_per_hz: -174       # Table II "Noise Power Density (N_0)": -174 dBm/Hz
    noise_figure_db: 0           # SPEC 2
    uav_tx_dbm: 23               # Table II "Transmit Power (P_UAV, P_GBS)": 23, 43 dBm
    gbs_tx_dbm: 43
    uav_gain_dbi: 2              # Table II "Antenna Gain (G_UAV, G_GBS)": 2, 15 dBi
    gbs_gain_dbi: 15
    gbs_kappa: 3.5               # SPEC 2 (GBS log-distance path loss)
    gbs_d_ref_m: 1               # SPEC 2
    shadowing_sigma_db: 8        # SPEC 2
    rate_threshold_bps: 1e6      # R_th = 1 Mbit/s (Section VI, eq. of P_cov)
  propulsion:
    p0_w: 79.856                 # Table II "Profile (P_0) / Induced Power (P_ind)": 79.856 W
    pi_w: 88.628                 #   ... / 88.628 W
    u_tip_mps: 120               # Table II "Rotor Tip Speed (U_tip)": 120.0 m/s
    v0_mps: 4.03                 # Table II "Mean Induced Velocity (v_0)": 4.03 m/s
    d0: 0.6                      # Table II "Fuselage Drag Ratio (d_fus)": 0.6
    rho: 1.225                   # Table II "Air Density (rho)": 1.225 kg/m^3
    s: 0.05                      # Table II "Solidity (s_rotor) / Disc Area (A)": 0.05
    area_m2: 0.503               #   ... / 0.503 m^2
  reward:
    scheme: difference           # SPEC 6: local | team | difference; the default, chosen by the
                                 # SPEC 9 protocol (docs/learning.md)
    weights: [0.2, 0.3, 0.8, 1.2, 0.8]   # Table II "Multi-Objective Weights (w)" (ee, fair, load, cov, qos)
    penalty_boundary: 0.1        # SPEC 6 (docs/model.md)
    penalty_collision: 0.5       # SPEC 6 (docs/model.md)
  obs_grid: 3                    # SPEC 8 (pin)
  obs_cell_m: 250                # SPEC 8 (pin)
  state_grid: 8                  # SPEC 8 (pin: 8 x 8 occupancy grid)
  obs_global_grid: 0             # SPEC 8 option obs.global_grid (off: the default by measurement)

# Urban -> Suburban -> Rural (Section VI; SPEC 8 "Task chain"), M = 100 in every phase (Fig. 4).
# Table II "Episodes per Phase": 100. Table II "Mobility Model": hybrid RPGM & Gauss-Markov with
# "Velocity Memory (alpha_m) / Noise (sigma_z)": 0.8 / 1.0 m/s in every phase.
# Table II "Path Loss Model": probabilistic LoS/NLoS (Al-Hourani) in the environment of each phase.
chain:
  - name: urban
    environment: urban           # SPEC 2
    episodes: 100
    users:
      layout: thomas             # Thomas cluster process (eq. 6), SPEC 5
      num_users: 100             # Table II "User Density (M)"
      num_hotspots: 4            # SPEC 5
      sigma_pop_m: 100           # SPEC 5
      background_share: 0.3      # (suburban parameters, unused by thomas)
      num_clusters: 3
      cluster_sigma_m: 200
      alpha_m: 0.8
      sigma_z_mps: 1.0
      reference_speed_mps: 0.5   # docs/model.md
  - name: suburban
    environment: suburban        # SPEC 2
    episodes: 100
    users:
      layout: gmm                # GMM + uniform background (eq. 7), SPEC 5
      num_users: 100
      num_hotspots: 4            # (urban parameters, unused by gmm)
      sigma_pop_m: 100
      background_share: 0.3      # SPEC 5
      num_clusters: 3            # SPEC 5
      cluster_sigma_m: 200       # SPEC 5
      alpha_m: 0.8
      sigma_z_mps: 1.0
      reference_speed_mps: 0.5
  - name: rural
    environment: suburban        # SPEC 2: the Rural phase uses the suburban constants
    episodes: 100
    users:
      layout: poisson            # homogeneous Poisson (eq. 8), SPEC 5
      num_users: 100
      num_hotspots: 4            # (unused by poisson)
      sigma_pop_m: 100
      background_share: 0.3
      num_clusters: 3
      cluster_sigma_m: 200
      alpha_m: 0.8
      sigma_z_mps: 1.0
      reference_speed_mps: 0.5

# G-MAPPO (Algorithm 1). Table II "Clipping Ratio": 0.2 linearly annealed, and "Initial Entropy
# Weight": 0.05 exponentially annealed (x0.99 per episode, SPEC 8) are fixed in core/rl/schedules.h.
training:
  interval: 50                   # Table II "Federated Aggregation Interval": 50 steps
  epochs: 10                     # Table II "Mini-batch Size (B_size) / Epochs (E_ppo)": 10
  minibatch: 64                  #   ... 64
  actor_hidden: [128, 128]       # Table II "Hidden Layers D_h (Actor, Critic)": [128, 128]
  critic_hidden: [128, 128]
  critic_epochs: 5               # (not in Table II) critic passes per interval
  critic_minibatch: 64           # (not in Table II)
  actor_lr: 1.0e-4               # Table II "Learning Rate (Actor, Critic)": 1e-4, 1e-3
  critic_lr: 1.0e-3
  gamma: 0.99                    # Table II "Discount (gamma) / GAE (lambda)": 0.99 / 0.95
  gae_lambda: 0.95
  cosine_delta: 0.01             # SPEC 8, delta of eq. 20
  kmeans_altitude_m: 100         # SPEC 8, static K-means hover altitude
  # SPEC 8's learning choices (docs/training.md), at the first build's behaviour:
  normalize_advantages: true     # per-minibatch advantage normalisation
  gdpo_memory: running           # GDPO statistics over the whole chain (running | per_task | ema)
  gdpo_ema_decay: 0.9            # (ema only)
  schedule_horizon: run          # clip 0.2 -> 0 linearly and entropy 0.05 x 0.99^episode over the run
  clip_floor: 0
  entropy_floor: 0
  # The standard PPO recipe's details that Table II does not mention either way (SPEC 8; MAPPO,
  # CleanRL). On here (and by default) because without them the policy does not learn on this env:
  # Urban, 100 episodes, seeds 1-5, sampled frozen coverage minus the untrained actor's is -0.019
  # without observation normalisation and +0.08 to +0.10 with it (docs/learning.md).
  normalize_observations: true   # running mean / variance per feature, federated at the GBS
  obs_clip: 10                   # the normalised observation's clip (gym's NormalizeObservation)
  normalize_values: true         # ValueNorm of the multi-head critic's targets (MAPPO)
  actor_max_grad_norm: 0.5       # gradient-norm clipping at the GBS (CleanRL's 0.5)
  critic_max_grad_norm: 0.5

# Fed-MADDPG baseline (SPEC 8); learning rates, hidden sizes and discount as Table II.
maddpg:
  actor_hidden: [128, 128]
  critic_hidden: [128, 128]
  activation: tanh
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau_polyak: 0.01
  temperature: 1.0
  logit_l2: 1.0e-3
  batch_size: 64
  replay_capacity: 20000         # 100 episodes of 200 steps
  warmup: 1000

evaluation:                      # SPEC 9 frozen-policy evaluation at every phase end: the current and
  episodes: 10                   # the untrained policy on every phase, 10 episodes each, greedy
  mode: greedy                   # (sampled: scfl eval --sampled)
