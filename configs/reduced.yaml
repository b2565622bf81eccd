# The reduced reproduction of `make run` (scripts/run-main.sh, docs/experiments.md): the paper's
# sizes (M = 100, N = 4, 200 steps, Table II hyperparameters) on the full Urban -> Suburban -> Rural
# chain, shortened to 30 episodes per phase, with 5 frozen evaluation episodes per (policy, phase)
# instead of 10. `make run` sweeps scfl, fed_mappo, fed_mappo_ewc and static_kmeans over seeds 1-3
# on it (about 20 s per learning run on one core here). Too short to reproduce the paper's numbers:
# it shows the pipeline (sweep, report, figures) end to end. The full experiments: configs/paper.yaml.
# Everything not given is the paper's value (configs/paper.yaml, core/experiment/config.h).

run:
  method: scfl
  seed: 1

chain:
  - {preset: urban, episodes: 30, users: {num_users: 100}}
  - {preset: suburban, episodes: 30, users: {num_users: 100}}
  - {preset: rural, episodes: 30, users: {num_users: 100}}

maddpg:
  replay_capacity: 18000         # the whole run (90 episodes of 200 steps), if fed_maddpg is added

evaluation:                      # SPEC 9: at every phase end, the current and the untrained policy
  episodes: 5                    # act frozen on every phase (evaluations.csv); the paper: 10
  mode: greedy
