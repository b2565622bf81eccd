# configs/paper.yaml (Table II, with the standard PPO recipe's details that paper.yaml turns on)
# plus the departures that the SPEC 9 learning protocol measured to make SCFL learn best, each
# named with its reason (docs/learning.md has every number; seeds 1-5 chose, 6-10 confirm):
#
#   chain.N.episodes: 100 -> 300 per phase (60,000 env steps a phase; the issue allows up to 1,000)
#     Urban, seeds 1-5, sampled frozen coverage / J_load minus the untrained actor's: +0.096 /
#     +0.097 after 100 episodes, +0.116 / +0.129 after 300 (+0.128 / +0.160 after 600 with shared
#     load credit: more helps, at twice the cost; the outside PPO plateaus after about 60,000 steps).
#   training.clip_floor: 0 -> 0.2 and training.entropy_floor: 0 -> 0.05
#     the clip and entropy weight stay at Table II's initial values instead of annealing (the clip
#     to 0 by the chain's end freezes the last task; the reference PPO keeps both constant).
#     Urban, 100 episodes: +0.096 / +0.099 constant against +0.081 / +0.079 annealed.
#   env.reward.load_credit: shared -> difference (SPEC 6)
#     r_Load = J_load - J_load_{-i}: the shared J_load was 75 % of every UAV's reward and carried no
#     per-UAV credit. Urban, 300 episodes: J_load +0.129 against +0.107 shared (coverage +0.116
#     against +0.130); at 100 episodes the seed-to-seed spread halves (coverage interval +-0.037
#     against +-0.061).
#   Not departed from: training.rollout_envs stays 1 (one env). 4 env copies gained on seeds 1-5
#     (Urban sampled coverage +0.013 +- 0.011 paired against one env) but not on the held-out
#     seeds 6-10 (-0.022 +- 0.030), nor at 100 episodes (docs/learning.md, "Parallel rollouts").
#
# Everything else is paper.yaml's: Table II's actor lr 1e-4 (the first tuned.yaml took 1e-3, which
# learns less once observations are normalised: +0.077 against +0.096), the reward scheme
# difference, no global map, the env model, the network sizes and the task chain.
# This file lists only the keys it changes, plus the recipe's details written out.

run:
  method: scfl
  seed: 1

env:
  reward:
    scheme: difference           # the default (SPEC 6)
    load_credit: difference      # departure (see above)
  obs_global_grid: 0             # the default (SPEC 8 option, off by measurement)

chain:
  - {preset: urban, episodes: 300}
  - {preset: suburban, episodes: 300}
  - {preset: rural, episodes: 300}

training:
  actor_lr: 1.0e-4               # Table II
  clip_floor: 0.2                # departure: constant clip 0.2 (see above)
  entropy_floor: 0.05            # departure: constant entropy weight 0.05 (see above)
  normalize_observations: true   # the recipe (paper.yaml, the defaults)
  normalize_values: true
  actor_max_grad_norm: 0.5
  critic_max_grad_norm: 0.5

maddpg:
  replay_capacity: 60000         # the phase's 300 episodes of 200 steps, as paper.yaml's 100

evaluation:
  episodes: 10
  mode: greedy
