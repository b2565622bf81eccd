# configs/paper.yaml (Table II) with the one departure that the SPEC 9 learning protocol measured to
# matter, named with its reason (docs/learning.md has the numbers):
#
#   training.actor_lr: 1.0e-4 -> 1.0e-3
#     At Table II's 1e-4 the actor barely moves in 100 episodes per phase (an independent
#     implementation saw entropy 1.946 -> 1.74-1.83 in 60 episodes; here the frozen policy is within
#     noise of its untrained actor, docs/learning.md). 1e-3 is the smallest rate at which the policy
#     visibly changes within a phase.
#
# Everything else is paper.yaml's, including the open choices SPEC leaves to measurement
# (reward scheme difference, no global map, the learning choices at the first build's values).
# This file lists only the keys it changes; the rest come from the defaults, which are Table II.

run:
  method: scfl
  seed: 1

env:
  reward:
    scheme: difference           # the default (SPEC 6, chosen by the protocol)
  obs_global_grid: 0             # the default (SPEC 8 option, off by measurement)

training:
  actor_lr: 1.0e-3               # departure from Table II (1e-4), see above

evaluation:
  episodes: 10
  mode: greedy
