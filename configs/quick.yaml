# A short run of the paper's sizes (M = 100, 200 steps, Table II hyperparameters) with 25 episodes
# per phase instead of 100: about 10 s embedded for scfl on an idle 2-core machine (29 s distributed).
# Measured: 25 Urban episodes are too few for SCFL's reward to rise visibly against an untrained
# policy on the same users (docs/model.md, "What G-MAPPO learns").
# Everything not given is the paper's value (configs/paper.yaml, core/experiment/config.h).

run:
  method: scfl
  seed: 1

chain:
  - {preset: urban, episodes: 25, users: {num_users: 100}}
  - {preset: suburban, episodes: 25, users: {num_users: 100}}
  - {preset: rural, episodes: 25, users: {num_users: 100}}

maddpg:
  replay_capacity: 15000         # the whole run (75 episodes of 200 steps)

evaluation:                      # SPEC 9: at every phase end, the current and the untrained policy
  episodes: 10                   # act frozen on every phase (evaluations.csv)
  mode: greedy
