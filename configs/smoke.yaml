# A seconds-long run of the paper's chain (Urban -> Suburban -> Rural) for tests and CI: small M, short
# episodes, few epochs; every method (including Fed-MADDPG, whose warm-up and batch are small enough
# that it updates) completes it in a few seconds. Everything not given is the paper's value
# (configs/paper.yaml, core/experiment/config.h).

run:
  method: scfl
  seed: 1

env:
  horizon: 20                    # steps per episode (paper: 200)

chain:
  - {preset: urban, episodes: 2, users: {num_users: 20}}
  - {preset: suburban, episodes: 2, users: {num_users: 20}}
  - {preset: rural, episodes: 2, users: {num_users: 20}}

training:
  interval: 10                   # 2 aggregations per episode
  epochs: 2                      # 2 rounds per aggregation (10 samples < minibatch 64: one minibatch)

maddpg:
  batch_size: 16
  warmup: 16                     # updates from step 16 on (the chain has 120 steps)
  replay_capacity: 200

evaluation:
  episodes: 2                    # frozen evaluation at every phase end (paper: 10)
