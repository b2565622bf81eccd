# A short run (about 20 s embedded for scfl on 2 cores, 20-25 s for fed_mappo): the paper's sizes (M = 100, 200 steps,
# Table II hyperparameters) with fewer episodes per phase, enough for the learning curves to move.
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
