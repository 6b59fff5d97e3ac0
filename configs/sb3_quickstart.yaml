# Flat goal-conditioned SB3 baselines beside the floor, on the paper's graph G1 (docs/sb3.md).
name: sb3_quickstart
seeds: 1
protocol:
  epochs: 100
  eval_every: 10
systems:
  random: {}
  flat_ppo: {}
  flat_sac: {}
  flat_sac_her:
    type: flat_sac
    her: true
