# Random acyclic graphs from the seeded generator (envs/graphs.py), two per depth 1..5, from
# the development split. Tune systems and choose defaults here, never on random-test.
purpose: "Random graphs, development split: for tuning and choosing defaults"
defaults:
  seeds: 10
  protocol: {epochs: 500, trials_per_epoch: 8, trial_steps: 70, eval_every: 10}
  systems: {hgrail: {}, mgrail: {}, bandit_mdb: {}, random: {}, oracle: {}}
random_graphs: {split: development, depths: [1, 2, 3, 4, 5], per_depth: 2}
